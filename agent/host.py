"""One UAV's onboard run under the platform's rules, wherever it runs (its own process,
`agent.process`; the in-process harness, `deploy.local`).

:class:`OnboardHost` builds the onboard (`agent.loader.Resolved.build`) and calls it per
tick (``decide`` then ``finish``, or ``tick``), and checks what comes back before it goes
anywhere:

- the setpoint must be a :class:`~protocol.messages.Setpoint` answering the frame's tick and
  UAV, with finite velocities and yaw rate, and radio packets of bytes the wire can carry
  (:data:`~protocol.messages.MAX_RADIO_ITEMS` of at most
  :data:`~protocol.messages.MAX_RADIO_ITEM_BYTES`); a packet over the radio's 60-byte MTU
  goes on, to be dropped by the radio medium, and is said once in the log;
- the telemetry must be None or a :class:`~protocol.messages.Telemetry` of the frame's tick
  and UAV with a finite pose. An onboard that has never returned one has the flow deck's
  pose reported for it every second tick (the monitor waits for the last).

An exception inside the onboard, or an answer that breaks these rules, is an
:class:`OnboardError`: one line naming the onboard, the exception's last line and the
user's file and line. The UAV's agent is then dead for the rest of the run (its caller stops
it); the others go on.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
from typing import Any

from agent.interface import OnboardConfig
from agent.loader import Resolved, blame, clip, last_line, source_of, where
from protocol.messages import (
    MAX_RADIO_ITEM_BYTES,
    MAX_RADIO_ITEMS,
    SensorFrame,
    Setpoint,
    Telemetry,
)
from protocol.radio import MTU

#: the platform's telemetry for an onboard without its own: every this many ticks
FILLER_EVERY = 2


class OnboardError(RuntimeError):
    """The onboard cannot go on; ``str(err)`` is the one line that says why."""


class OnboardHost:
    """Agent ``uav``'s onboard (``resolved``), built and run per tick (module docstring)."""

    def __init__(self, resolved: Resolved, uav: int, seed: int, config: OnboardConfig) -> None:
        self.resolved = resolved
        self.uav = uav
        self.name = resolved.name
        self.error: str | None = None
        self._told = False  # the onboard has returned a telemetry of its own
        self._pending: Telemetry | None = None
        self._oversize_said = False
        self.radio_sent = self.radio_bytes = self.radio_received = 0
        #: malformed frames its caller dropped (added to the telemetry's count)
        self.rejected = 0
        try:
            self.onboard: Any = resolved.build(uav, seed, config)
        except Exception as exc:
            raise self._raised("building it", exc) from None
        self._split = _splits(type(self.onboard))
        cls: Any = type(self.onboard)
        self._at = where(*source_of(getattr(cls, "decide" if self._split else "tick")))
        self._at_finish = where(*source_of(cls.finish)) if self._split else self._at

    def tick(self, frame: SensorFrame) -> tuple[Setpoint, Telemetry | None]:
        """:meth:`decide`, then :meth:`finish`."""
        sp = self.decide(frame)
        return sp, self.finish(frame)

    def decide(self, frame: SensorFrame) -> Setpoint:
        """The onboard's setpoint for ``frame``, checked."""
        try:
            if self._split:
                out = self.onboard.decide(frame)
            else:
                answer = self.onboard.tick(frame)
                if not (isinstance(answer, tuple) and len(answer) == 2):
                    raise self._broke(
                        f"tick returned {type(answer).__name__}, not (Setpoint, Telemetry | None)"
                    )
                out, self._pending = answer
        except OnboardError:
            raise
        except Exception as exc:
            raise self._raised("decide" if self._split else "tick", exc) from None
        sp = self._setpoint(frame, out)
        self.radio_received += len(frame.radio)
        self.radio_sent += len(sp.radio)
        self.radio_bytes += sum(len(r) for r in sp.radio)
        return sp

    def finish(self, frame: SensorFrame) -> Telemetry | None:
        """The onboard's telemetry for ``frame`` (after its setpoint has gone), checked."""
        if self._split:
            try:
                tel = self.onboard.finish(frame)
            except Exception as exc:
                raise self._raised("finish", exc) from None
        else:
            tel, self._pending = self._pending, None
        if tel is None:
            if self._told or frame.tick % FILLER_EVERY:
                return None
            return Telemetry(
                frame.tick,
                self.uav,
                frame.est,
                radio_packets_sent=self.radio_sent,
                radio_bytes_sent=self.radio_bytes,
                radio_packets_received=self.radio_received,
                rejected_messages=self.rejected,
            )
        at = self._at_finish
        if type(tel) is not Telemetry:
            raise self._broke(f"returned {type(tel).__name__} where a Telemetry or None is due", at)
        if tel.tick != frame.tick or tel.uav != frame.uav:
            raise self._broke(
                f"telemetry of tick {tel.tick}, UAV {tel.uav} answers the frame of tick "
                f"{frame.tick}, UAV {frame.uav}",
                at,
            )
        if len(tel.pose) != 3 or not all(_finite(v) for v in tel.pose):
            raise self._broke(f"telemetry pose {tel.pose!r:.60} is not three finite numbers", at)
        self._told = True
        if self.rejected:
            tel = dataclasses.replace(tel, rejected_messages=tel.rejected_messages + self.rejected)
        return tel

    # -- the checks ---------------------------------------------------------------------------

    def _setpoint(self, frame: SensorFrame, sp: Any) -> Setpoint:
        if type(sp) is not Setpoint:
            raise self._broke(f"returned {type(sp).__name__} where a Setpoint is due")
        if sp.tick != frame.tick or sp.uav != frame.uav:
            raise self._broke(
                f"setpoint of tick {sp.tick!r}, UAV {sp.uav!r} answers the frame of tick "
                f"{frame.tick}, UAV {frame.uav}"
            )
        values = (sp.vx, sp.vy, sp.yaw_rate)
        for name, v in zip(("vx", "vy", "yaw_rate"), values, strict=True):
            if not _finite(v):
                raise self._broke(f"setpoint {name} = {v!r:.30} is not a finite number")
        radio = sp.radio
        if type(radio) is not tuple or not all(type(r) is bytes for r in radio):
            radio = self._radio(radio)
        if len(radio) > MAX_RADIO_ITEMS or any(len(r) > MAX_RADIO_ITEM_BYTES for r in radio):
            raise self._broke(
                f"radio of {len(radio)} packets of up to {max(map(len, radio))} bytes: at most "
                f"{MAX_RADIO_ITEMS} of {MAX_RADIO_ITEM_BYTES} go on the wire (the radio's MTU "
                f"is {MTU})"
            )
        if not self._oversize_said and any(len(r) > MTU for r in radio):
            self._oversize_said = True
            big = max(map(len, radio))
            print(
                f"agent {self.uav}: onboard {self.name} sent a {big}-byte radio packet: the "
                f"radio drops packets over {MTU} bytes ({self._at}); said once",
                file=sys.stderr,
            )
        if all(type(v) is float for v in values) and radio is sp.radio:
            return sp
        return Setpoint(sp.tick, sp.uav, float(sp.vx), float(sp.vy), float(sp.yaw_rate), radio)

    def _radio(self, radio: Any) -> tuple[bytes, ...]:
        if not isinstance(radio, tuple | list):
            raise self._broke(f"setpoint radio is a {type(radio).__name__}, not a tuple of bytes")
        out = []
        for r in radio:
            if not isinstance(r, bytes | bytearray):
                raise self._broke(f"radio packet is a {type(r).__name__}, not bytes")
            out.append(bytes(r))
        return tuple(out)

    def _broke(self, what: str, at: str | None = None) -> OnboardError:
        self.error = clip(f"onboard {self.name} {what} ({at or self._at})")
        return OnboardError(self.error)

    def _raised(self, phase: str, exc: BaseException) -> OnboardError:
        at = where(*blame(exc.__traceback__, self.resolved.files))
        self.error = clip(f"onboard {self.name} raised {last_line(exc)} in {phase} ({at})")
        return OnboardError(self.error)


def _splits(cls: type) -> bool:
    """Whether to call ``decide`` and ``finish`` (`agent.interface.SplitOnboard`): the class
    has both, and no ``tick`` of a subclass of the one that defines ``decide``."""
    mro = cls.__mro__

    def owner(name: str) -> int | None:
        return next((k for k, c in enumerate(mro) if name in vars(c)), None)

    decide, finish, tick = owner("decide"), owner("finish"), owner("tick")
    if decide is None or finish is None:
        return False
    return tick is None or tick >= decide


def _finite(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
