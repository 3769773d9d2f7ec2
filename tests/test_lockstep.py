"""The world's lockstep against a scripted agent that loses frames: the run stays the seed's."""

from __future__ import annotations

import threading
from collections import Counter

import zenoh

from protocol import keys
from protocol.messages import TICK_S, SensorFrame, Setpoint, Truth, decode_as
from protocol.zconfig import endpoint, free_port, open_client, open_router
from world.process import WorldProcessConfig, run_world
from world.worldfile import load_world

TICKS = 20  # 2 s of simulated time


def test_that_a_lost_frame_is_sent_again_and_no_answer_is_missed() -> None:
    router = endpoint(free_port())
    run = "lockstep_resend"
    seen: Counter[int] = Counter()
    truths: list[Truth] = []
    final = threading.Event()
    with open_router(router), open_client(router) as agent, open_client(router) as world:
        pub = agent.declare_publisher(keys.setpoint(run, 0))

        def on_frame(sample: zenoh.Sample) -> None:
            f = decode_as(sample.payload.to_bytes(), SensorFrame)
            seen[f.tick] += 1
            if f.tick % 5 == 0 and seen[f.tick] == 1:
                return  # "lost": only the world's repeat of it is answered
            pub.put(Setpoint(tick=f.tick, uav=0, vx=0.1, vy=0.0, yaw_rate=0.0).encode())

        def on_truth(sample: zenoh.Sample) -> None:
            truths.append(decode_as(sample.payload.to_bytes(), Truth))
            if truths[-1].final:
                final.set()

        sub = agent.declare_subscriber(keys.sensor(run, 0), on_frame)
        tsub = agent.declare_subscriber(keys.truth(run), on_truth)
        token = agent.liveliness().declare_token(keys.alive(run, "agent", 0))
        stop = threading.Event()
        rc: list[int] = []
        t = threading.Thread(
            target=lambda: rc.append(
                run_world(
                    world,
                    WorldProcessConfig(
                        run=run,
                        world=load_world("two_rooms"),
                        n_agents=1,
                        duration_s=TICKS * TICK_S,
                        wait_monitor=False,
                    ),
                    stop,
                )
            )
        )
        t.start()
        try:
            assert final.wait(60.0), "the world never sent its final tick"
        finally:
            stop.set()
            t.join(30.0)
        token.undeclare()
        sub.undeclare()
        tsub.undeclare()
    assert not t.is_alive() and rc == [0]
    # every tick was answered: each fifth after one repeat, the others at once
    assert truths[-1].missed_setpoints == (0,)
    assert [seen[k] for k in range(TICKS + 1)] == [2 if k % 5 == 0 else 1 for k in range(TICKS + 1)]
    assert [m.tick for m in truths] == list(range(TICKS + 1))
