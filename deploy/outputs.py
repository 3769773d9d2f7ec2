"""The monitor's picture files: the Rerun recording, fed as messages arrive, and report.png
(with report.svg), drawn at the end."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from agent.params import ExplorationParams
from deploy.metrics import CoverageTruth
from deploy.recording_budget import BudgetConfig, RecordingBudget
from deploy.scoring import COVERAGE_EVERY_TICKS, AgentTrack, Mission, Scorer, onboard_label
from deploy.summary import Summary
from protocol import map_window
from protocol.messages import Telemetry, Truth

TRUTH_LOG_EVERY = 2  # ticks between true poses in the recording (5 Hz is plenty to watch)


class Outputs:
    """The recording (always) and the report picture of one run in ``out``."""

    def __init__(
        self,
        mission: Mission,
        out: Path,
        viewer_url: str | None,
        budget: BudgetConfig | None = None,
    ) -> None:
        from deploy.recording import Recorder, RecorderConfig  # rerun is slow to import
        from deploy.recording_scene import Scene

        # matplotlib is slow to import too: import it while the mission runs, not after it
        self._warm = threading.Thread(target=_import_report, name="import-report", daemon=True)
        self._warm.start()

        world, n_agents, duration_s = mission.world, mission.n_agents, mission.options.duration_s
        self.world = world
        self.out = out
        self.offsets: dict[int, tuple[float, ...]] = {}  # the map offsets logged, per agent
        scene = Scene(world.name, world.walls, world.starts[:n_agents], n_agents, duration_s)
        # the map side the agents fly, when the launcher told it (else each map's own)
        config = RecorderConfig(map_size=mission.options.map_size or RecorderConfig.map_size)
        self.rec = Recorder(out / "recording.rrd", scene, config, viewer_url=viewer_url)
        self.budget = RecordingBudget(out / "recording.rrd", budget, duration_s)
        self._counts: dict[tuple[str, int], int] = {}  # data of each kind and agent so far
        self._name_onboard(world.name, onboard_label(mission))

    def _name_onboard(self, world: str, onboard: str) -> None:
        """The recording's name says the world and the onboard flown; so does ``onboard``."""
        import rerun as rr

        self.rec.rec.send_recording_name(f"{world} · {onboard}")
        self.rec.rec.log("onboard", rr.TextDocument(f"onboard: {onboard}"), static=True)

    def _keeps(self, kind: str, uav: int = -1) -> bool:
        """Whether this one of ``kind`` (of agent ``uav``) goes in, within the budget."""
        n = self._counts.get((kind, uav), 0)
        self._counts[(kind, uav)] = n + 1
        return self.budget.keeps(n)

    def truth(self, msg: Truth, coverage: CoverageTruth) -> None:
        self.budget.check(msg.tick, msg.t_s)
        if (msg.tick % TRUTH_LOG_EVERY == 0 and self._keeps("truth")) or msg.final:
            poses = np.asarray(msg.poses, dtype=np.float64)
            self.rec.log_truth(msg.tick, msg.t_s, poses, np.asarray(msg.alive, dtype=bool))
        if msg.tick % COVERAGE_EVERY_TICKS == 0 or msg.final:
            self.rec.log_scalars(
                msg.tick,
                msg.t_s,
                {
                    "coverage/truth": 100.0 * coverage.fraction,
                    "radio/sent": float(msg.radio.sent),
                    "radio/delivered": float(msg.radio.delivered),
                    "radio/dropped": float(msg.radio.dropped),
                    "safety/wall_contacts": float(msg.wall_contacts),
                    "safety/uav_contacts": float(msg.uav_contacts),
                },
            )

    def telemetry(self, msg: Telemetry, t_s: float, track: AgentTrack) -> None:
        if self.offsets.get(msg.uav) != msg.map_offset:
            self.offsets[msg.uav] = msg.map_offset
            self.rec.log_map_offset(msg.uav, msg.map_offset)
        if msg.tick % TRUTH_LOG_EVERY == 0 and self._keeps("pose", msg.uav):
            others = np.array(msg.others, dtype=np.float64).reshape(-1, 4)
            self.rec.log_agent_pose(msg.tick, t_s, msg.uav, np.asarray(msg.pose), others)
        if (msg.slam_map is not None or msg.coverage_map is not None) and self._keeps(
            "maps", msg.uav
        ):
            if msg.map_window is None:
                self.rec.log_agent_maps(
                    msg.tick, t_s, msg.uav, (track.slam_map, track.coverage_map)
                )
            else:  # buffered as the parts that came, sent whole
                r0, c0 = msg.map_window[:2]
                at = (msg.map_size, r0, c0)
                self.rec.log_agent_maps(msg.tick, t_s, msg.uav, map_window.parts(msg), at)
            if track.coverage_map is not None:
                # the share of the free area it knows as seen (cells beyond the walls, a
                # map's errors, would count: at most 100 %)
                seen_m2 = float(np.count_nonzero(track.coverage_map)) * msg.cell_m**2
                pct = min(100.0, 100.0 * seen_m2 / max(self.world.free.area_m2, 1e-9))
                self.rec.log_scalars(msg.tick, t_s, {f"coverage/agent{msg.uav}": pct})

    def close(self, scorer: Scorer, summary: Summary) -> None:
        """Finish the recording and draw the report, at once: the recording's last columns
        go out (much of it in rerun's own threads) while the report is drawn."""
        failed: list[BaseException] = []

        def close_recording() -> None:
            try:
                self.rec.close()
            except Exception as exc:  # raised below, in the caller's thread
                failed.append(exc)

        closer = threading.Thread(target=close_recording, name="close-recording")
        closer.start()
        try:
            self._report(scorer, summary)
        finally:
            closer.join(timeout=self.rec.config.close_timeout_s + 30.0)
        if failed:
            raise failed[0]

    def _report(self, scorer: Scorer, summary: Summary) -> None:
        self._warm.join(timeout=30.0)
        from deploy.report import AgentPanel, ReportData, write_report

        ticks = sorted(scorer.truth_poses)
        panels = [
            AgentPanel(
                id=i,
                slam_map=a.slam_map,
                coverage_map=a.coverage_map,
                path_map=np.array([a.poses[t] for t in sorted(a.poses)]).reshape(-1, 3),
                path_true=np.array([scorer.truth_poses[t][i] for t in ticks]).reshape(-1, 3),
            )
            for i, a in enumerate(scorer.agents)
        ]
        cell = next((a.last.cell_m for a in scorer.agents if a.last is not None), 0.1)
        size = next((a.slam_map.shape[0] for a in scorer.agents if a.slam_map is not None), 100)
        data = ReportData(
            world_name=self.world.name,
            seed=scorer.mission.seed,
            walls=self.world.walls,
            # each map frame's origin (its start, less the map offset): walls drawn in it
            map_origins=np.array([scorer.faults.origin_at(i, 0) for i in range(scorer.n)]),
            agents=panels,
            map_size=size,
            cell_m=cell,
            coverage_truth=summary.coverage.series,
            metrics=_key_metrics(summary),
            t50_s=summary.coverage.t50_s,
            t90_s=summary.coverage.t90_s,
            stamp_s=ExplorationParams().dt_stamp_s,
        )
        write_report(self.out / "report.png", data)


def _import_report() -> None:
    """Import what the report needs at the run's end (its shut-down is the critical path)."""
    import matplotlib.backends.backend_agg
    import matplotlib.figure  # noqa: F401


def _key_metrics(summary: Summary) -> dict[str, str]:
    """The report title's figures, with their units."""
    ates = [a.ate_rmse_m for a in summary.per_agent if a.ate_rmse_m is not None]
    icp = summary.icp.trans_err_m_median
    cov = summary.coverage
    return {
        "coverage": f"{100.0 * cov.final:.1f} %",
        "t50": "–" if cov.t50_s is None else f"{cov.t50_s:g} s",
        "t90": "–" if cov.t90_s is None else f"{cov.t90_s:g} s",
        "SLAM ATE (median)": f"{100.0 * float(np.median(ates)):.1f} cm" if ates else "–",
        "ICP error (median)": "–" if icp is None else f"{100.0 * icp:.1f} cm",
        "contacts (walls / UAVs)": f"{summary.safety.wall_contacts} / "
        f"{summary.safety.uav_contacts}",
    }
