"""Hold and go: in lockstep the world holds before a tick until the supervisor says go.

The world holds before every tick of the run configuration's ``hold_ticks`` (those a process
fault is due on; every tick in a run driven from a script) and publishes ``run/control``
hold; the supervisor applies what is due there and publishes go (naming the robots it killed,
which the world marks dead before the tick).  A driven run goes only up to the tick the
script stepped to (``go_before``).
"""

from __future__ import annotations

import contextlib
import threading
import time

from protocol.bus import Bus
from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys
from protocol.messages import Control


class HoldControl:
    """The world's hold and the supervisor's go, for one run."""

    def __init__(self, bus: Bus, keys: Keys, changed: threading.Condition, driven_lockstep: bool) -> None:
        self.bus, self.keys, self.changed = bus, keys, changed
        self.holding: int | None = None
        """The tick the world holds before, until the go (lockstep)."""
        self.ended: float | None = None
        """perf_counter when the world announced the end."""
        self.at_holds = driven_lockstep
        """Live actions wait for the next hold (the world holds before every tick)."""
        self.go_before: int | None = 0 if driven_lockstep else None
        """A driven lockstep run: the world may run the ticks before this one (None: every tick)."""
        self.gone: list[int] = []
        """Robots killed at this hold: the go tells the world."""

    def on_control(self, key: str, payload: bytes) -> None:
        """The bus's callback for ``run/control`` (under the bus lock)."""
        with contextlib.suppress(CodecError):
            control = decode(payload, Control)
            if control.action == "hold":
                self.holding = control.tick
                self.changed.notify_all()
            elif control.action == "end" and self.ended is None:
                self.ended = time.perf_counter()

    def may_go(self, holding: int) -> bool:
        return self.go_before is None or holding < self.go_before

    def release(self, holding: int) -> None:
        """Say go for ``holding``, with the robots killed at it."""
        self.holding = None
        gone, self.gone = self.gone, []
        self.bus.publish(self.keys.control(), encode(Control(action="go", tick=holding, gone=gone)))
