"""SIGSTOP one process of a lockstep run (by PID, from the supervisor's announcement) once
the world passes a tick, SIGCONT it some seconds later: the stall tests' harness."""

from __future__ import annotations

import os
import re
import signal
import threading
import time
from pathlib import Path

from deploy.runconfig import scenario_params
from deploy.scenario import Scenario
from deploy.supervisor import Supervisor


class Freezer:
    """Stops the run's ``role`` process at ``stop_at_tick`` for ``stopped_s``; the wall clock
    of the stop, the world's tick at the stop and just before the resume."""

    def __init__(self, role: str, stop_at_tick: int, stopped_s: float) -> None:
        self.role, self.stop_at_tick, self.stopped_s = role, stop_at_tick, stopped_s
        self.pid: int | None = None
        self.supervisor: Supervisor | None = None
        self.stopped_ns = 0
        self.stopped_at_tick = -1
        self.tick_at_resume = -1
        self.thread = threading.Thread(target=self._freeze, daemon=True)

    def announce(self, text: str) -> None:
        match = re.search(rf"started {self.role} \(pid (\d+)\)", text)
        if match:
            self.pid = int(match.group(1))

    def progress(self, tick: int, total: int) -> None:
        if not self.thread.is_alive() and not self.stopped_ns:
            self.thread.start()

    def _freeze(self) -> None:
        assert self.pid is not None and self.supervisor is not None
        while self.supervisor.tick < self.stop_at_tick:
            time.sleep(0.001)
        os.kill(self.pid, signal.SIGSTOP)
        try:
            self.stopped_ns = time.time_ns()
            self.stopped_at_tick = self.supervisor.tick
            time.sleep(self.stopped_s)
            self.tick_at_resume = self.supervisor.tick  # the world's, as its tick messages say
        finally:
            os.kill(self.pid, signal.SIGCONT)


def run_frozen(scenario: Scenario, out: Path, freezer: Freezer) -> None:
    """Run ``scenario`` in distributed lockstep, recorded to ``out``, with ``freezer`` on it."""
    out.touch()
    supervisor = Supervisor(scenario, scenario_params(scenario), "lockstep", out, announce=freezer.announce)
    freezer.supervisor = supervisor
    try:
        supervisor.start()
        supervisor.wait(freezer.progress)
    finally:
        supervisor.stop()
        freezer.thread.join()
