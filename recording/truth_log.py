"""An observer node that keeps the ``world/truth`` stream as arrays, for the measures."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from protocol.bus import Bus
from protocol.codec import CodecError, decode
from protocol.keys import Keys
from protocol.messages import Truth


class TruthLog:
    """Every truth message of a run, in tick order."""

    def __init__(self, bus: Bus, keys: Keys) -> None:
        self.truths: list[Truth] = []
        self.malformed = 0
        self._sub = bus.subscribe(keys.truth(), self.on_truth)

    def on_truth(self, key: str, payload: bytes) -> None:
        try:
            self.truths.append(decode(payload, Truth))
        except CodecError:
            self.malformed += 1

    def poses(self) -> NDArray[np.float64]:
        """(T, N, 3) x, y, phi of every robot of the first truth's team, in id order (a robot
        that joined live, with a higher id, is left out)."""
        n = len(self.truths[0].robots) if self.truths else 0
        return np.array(
            [[(r.x, r.y, r.phi) for r in sorted(t.robots, key=lambda r: r.id)[:n]] for t in self.truths], dtype=float
        )

    def contacts(self) -> list[list[tuple[int, str, int]]]:
        return [[(c.a, c.other, c.index) for c in t.contacts] for t in self.truths]

    def close(self) -> None:
        self._sub.undeclare()
