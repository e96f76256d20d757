"""A run driven from a script: ``with formations.start(scenario) as run: run.step(100); run.kill(0)``.

The supervisor (deploy/supervisor.py) starts every process as ``formations run`` does and
runs its loop in a thread; the script queues live actions (deploy/live_actions.py) and, in
lockstep, releases the world tick by tick: the world holds before every tick until the
script's ``step`` lets it go, so what the script does falls between the same two ticks in
every run.  In realtime the clock runs on its own and an action takes effect when applied.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

from agents.params import Params
from deploy.live_actions import Actions, LiveAction
from deploy.pki import Authority
from deploy.report import report
from deploy.results import Result, from_recording
from deploy.runner import default_out
from deploy.scenario import Scenario
from deploy.supervisor import Supervisor, SupervisorError
from protocol.codec import CodecError, decode
from protocol.messages import Truth
from recording.paths import claim

ACTION_TIMEOUT_S = 60.0
"""Longest wait for the supervisor's loop to apply an action, or for the clock to move on
(a restart starts a whole process)."""


class LiveRun(Actions):
    """A running team, driven from this thread; a context manager (``formations.start``)."""

    def __init__(
        self,
        scenario: Scenario,
        params: Params,
        mode: str = "lockstep",
        out: Path | None = None,
        *,
        paper_literal: bool = False,
        secure: bool = True,
        authority: Authority | None = None,
        announce: Callable[[str], None] | None = None,
        speed: float = 1.0,
        spare_robots: int = 2,
    ) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"a live run is 'lockstep' or 'realtime', got {mode!r}")
        self.scenario, self.mode = scenario, mode
        self.out = claim(out or default_out(scenario), suffix_if_taken=out is None)
        self.supervisor = Supervisor(
            scenario,
            params,
            mode,
            self.out,
            paper_literal=paper_literal,
            extra_args={"world": ["--hold-timeout", "inf", "--speed", str(speed)]},
            announce=announce or (lambda text: None),
            secure=secure,
            authority=authority,
            driven=True,
            spare_robots=spare_robots,
        )
        self._latest: bytes | None = None
        self.supervisor.bus.subscribe(self.supervisor.keys.truth(), self._on_truth)
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self._result: Result | None = None
        self._started = 0.0

    # --- life cycle -------------------------------------------------------------

    def __enter__(self) -> LiveRun:
        self.begin()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if kind is None:
            self.finish()
        else:
            self.stop()

    def begin(self) -> None:
        """Start every process and the supervisor's loop; a lockstep run holds before tick 0."""
        try:
            self.supervisor.start()
        except BaseException:
            self.supervisor.stop()
            raise
        self._started = time.perf_counter()
        self._thread = threading.Thread(target=self._loop, name="formations-supervisor", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        try:
            self.supervisor.wait()
        except BaseException as error:  # noqa: BLE001 - handed to the script's thread
            self._failure = error
            with self.supervisor.changed:
                self.supervisor.finished = True
                self.supervisor.changed.notify_all()

    def _raise_failure(self) -> None:
        if self._failure is not None:
            raise SupervisorError(f"the run failed: {self._failure}") from self._failure

    def finish(self) -> Result:
        """Let the run go to its end; the result, measured from its recording."""
        if self._result is not None:
            return self._result
        sup = self.supervisor
        try:
            with sup.changed:
                sup.hold.go_before = None
                sup.changed.notify_all()
            if self._thread is not None:
                self._thread.join()
            self._raise_failure()
            wall_s = (sup.ended or time.perf_counter()) - self._started
        finally:
            sup.stop()
        summary = report(self.out)
        summary.update(mode=self.mode, wall_s=round(wall_s, 4), out=str(self.out), processes=len(sup.children))
        self._result = from_recording(self.out, summary)
        return self._result

    def stop(self) -> None:
        """End the run at once: every process stopped, the recording finished (incomplete)."""
        self.supervisor.stop()
        if self._thread is not None:
            self._thread.join(timeout=30)

    @property
    def result(self) -> Result:
        """The result, once the run has finished (``finish``, or the end of the ``with`` block)."""
        if self._result is None:
            raise RuntimeError("the run has not finished: call finish() or leave the with block")
        return self._result

    # --- the clock ----------------------------------------------------------------

    @property
    def tick(self) -> int:
        """Lockstep: the tick the world holds before (the ticks before it are done); realtime:
        the latest tick the world published."""
        return self.supervisor.tick

    @property
    def t_s(self) -> float:
        return self.tick * self.supervisor.config.dt

    @property
    def ticks(self) -> int:
        """The run's last tick."""
        return self.scenario.ticks

    def _wait(self, done: Callable[[], bool], what: str, timeout_s: float = ACTION_TIMEOUT_S) -> None:
        """Until ``done()``; SupervisorError if the clock made no progress for ``timeout_s``."""
        sup = self.supervisor
        deadline, seen = time.monotonic() + timeout_s, sup.tick
        with sup.changed:
            while not done():
                self._raise_failure()
                if sup.finished:
                    return
                if sup.tick != seen:  # a long step is no stall
                    deadline, seen = time.monotonic() + timeout_s, sup.tick
                if time.monotonic() > deadline:
                    raise SupervisorError(f"{what}: the run made no progress for {timeout_s:.0f} s")
                sup.changed.wait(0.1)
        self._raise_failure()

    def step(self, n: int = 1) -> int:
        """Lockstep: run ``n`` ticks and hold again; returns the tick the world holds before."""
        if self.mode != "lockstep":
            raise RuntimeError("step() is for lockstep runs; a realtime run's clock runs on its own")
        if n < 0:
            raise ValueError(f"step: n must be >= 0, got {n}")
        sup = self.supervisor
        target = min(self.ticks, self._held() + n)
        with sup.changed:
            sup.hold.go_before = target
            sup.changed.notify_all()
        self._wait(lambda: sup.hold.holding == target and sup.tick == target, f"step to tick {target}")
        return self.tick

    def _held(self) -> int:
        """The tick the world holds before (waiting for the world's first hold)."""
        sup = self.supervisor
        self._wait(lambda: sup.hold.holding is not None, "the world's first hold")
        return sup.hold.holding if sup.hold.holding is not None else sup.tick

    def wait_until(self, t_s: float) -> int:
        """Until the sim clock reaches ``t_s``: lockstep steps to its tick, realtime waits for it."""
        tick = min(self.ticks, self.scenario.tick_of(t_s))
        if self.mode == "lockstep":
            return self.step(max(0, tick - self._held()))
        self._wait(lambda: self.supervisor.tick >= tick, f"wait until t = {t_s:g} s")
        return self.tick

    # --- the world ---------------------------------------------------------------

    def _on_truth(self, key: str, payload: bytes) -> None:
        self._latest = payload

    def truth(self) -> Truth | None:
        """The latest ``world/truth`` (every robot's pose at its tick; None before the first)."""
        payload = self._latest
        if payload is None:
            return None
        try:
            return decode(payload, Truth)
        except CodecError:
            return None

    # --- actions -------------------------------------------------------------------

    def _act(self, action: LiveAction) -> float:
        sup = self.supervisor
        if self.mode == "lockstep":
            self._held()
        with sup.changed:
            if sup.finished:
                raise SupervisorError(f"{action.describe()}: the run is over")
            sup.actions.append(action)
            sup.changed.notify_all()
        if not action.done.wait(ACTION_TIMEOUT_S):
            self._raise_failure()
            raise SupervisorError(f"{action.describe()}: not applied within {ACTION_TIMEOUT_S:.0f} s")
        if action.error is not None:
            raise SupervisorError(f"{action.describe()}: {action.error}")
        assert action.t_s is not None
        return action.t_s

    def __repr__(self) -> str:
        return f"LiveRun({self.scenario.name!r}, mode={self.mode!r}, tick={self.tick}, out={str(self.out)!r})"
