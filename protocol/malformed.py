"""Malformed input, counted per key and reported at a bounded rate.

A process that ignores a message it cannot decode reports it at once when it
is the first for ``period_s``; what follows within the period is counted per
key and reported in one summary line, at most one every ``period_s``, and a
last one on ``flush``.  A flood of junk costs one /events line a second,
never one a message.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable

log = logging.getLogger(__name__)

SUMMARY_PERIOD_S = 1.0
"""Shortest wall time between two reports of one process (s)."""
MAX_KEYS_SHOWN = 5
"""Keys named in one summary, most frequent first."""


class MalformedLog:
    """Counts malformed messages per key; ``report(text)`` is called at a bounded rate.

    ``source`` names the process in its log; ``report`` publishes the line (an
    /events record); ``clock`` is the wall clock in seconds (injectable for tests).
    """

    def __init__(
        self,
        source: str,
        report: Callable[[str], None],
        period_s: float = SUMMARY_PERIOD_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.source, self.report, self.period_s, self.clock = source, report, period_s, clock
        self.counts: Counter[str] = Counter()
        """Malformed messages per key, since the start."""
        self._unreported: Counter[str] = Counter()
        self._last_report = -float("inf")
        self._last_error = ""

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def note(self, key: str, error: object) -> None:
        """One malformed message on ``key`` (``error`` says what was wrong with it)."""
        self.counts[key] += 1
        self._unreported[key] += 1
        self._last_error = f"{key}: {error}"
        if self.clock() - self._last_report >= self.period_s:
            self.flush()

    def flush(self) -> None:
        """Report what has not been reported yet (a no-op when nothing is)."""
        if not self._unreported:
            return
        more = sum(self._unreported.values())
        if more == 1:
            text = f"malformed message on {self._last_error}"
        else:
            keys = sorted(self._unreported.items(), key=lambda item: (-item[1], item[0]))
            parts = ", ".join(f"{key} x{n}" for key, n in keys[:MAX_KEYS_SHOWN])
            if len(keys) > MAX_KEYS_SHOWN:
                parts += f", {len(keys) - MAX_KEYS_SHOWN} more keys"
            text = f"{more} malformed messages ({parts}; {self.total} in all); the last on {self._last_error}"
        self._unreported.clear()
        self._last_report = self.clock()
        log.warning("%s: ignored %s", self.source, text)
        self.report(text)
