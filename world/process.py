"""The world as its own OS process: ``formations world`` or ``python -m world``.

It fetches the run's configuration from ``run/config``, waits for the
supervisor's start, then runs the clock: in lockstep it waits for every live
agent's command each tick (bounded by ``--tick-timeout``); in realtime it
steps on the wall clock at 1/dt, after WARMUP_TICKS lockstep ticks.  At the
end it publishes ``run/control`` end.

In lockstep the recorder is held in the loop too, loosely: the world runs at most
RECORDER_WINDOW ticks ahead of the latest truth the recorder says it has written
(``recorder/progress``), and at the end it waits for the last one.  A recorder that
is starved of CPU (or stopped) then slows the run instead of falling behind without
bound, and no truth waits in a buffer when the run's processes close their links.

A process without CPU for a few seconds (stopped, or on a loaded machine) expires the
others' 1 s leases from its own side once it resumes and closes its links, until they are
made again.  What is in flight then is not lost: the truths, the senses, the commands and
the recorder's progress go through zenoh-ext's cache and recovery (protocol/zenoh_bus.py
``keep``, ``recover``), and in lockstep a robot whose token vanishes is dead only once a
liveliness query DEATH_GRACE_S later confirms it (in realtime, where no one waits for it, a
silent robot stops at once, and moves again once its token is back).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
import time
from collections.abc import Sequence

from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys
from protocol.messages import Control, RunConfig, WorldTick
from protocol.transport import RECORDER_WAIT_S, add_transport_arguments, config_from_args, mesh_peers
from protocol.zenoh_bus import ZenohBus
from world.node import WorldNode
from world.ticks import run_ticks

log = logging.getLogger("world")

WARMUP_TICKS = 10
"""Realtime: the first ticks run in lockstep; the wall clock (and the deadlines) start after.
A 64-robot team missed its first ~5 ticks after a one-tick warm-up, and none after 10."""

RECORDER_WINDOW = 100
"""Lockstep: the most ticks the world runs ahead of the recorder's progress."""

TRUTH_CACHE = RECORDER_WINDOW
"""The truths the world keeps for a recorder that missed them (zenoh-ext's cache): in lockstep
the world publishes the truth of tick t - 1 only once the recorder has written t - 1 -
RECORDER_WINDOW, so at most RECORDER_WINDOW - 1 truths are ever unwritten."""

SENSE_CACHE = 1
"""The senses the world keeps per robot: in lockstep it publishes a robot's next sense only
once it has its command for the last one, so one is ever in flight."""

RECORDER_TIMEOUT_S = 60.0
"""Lockstep: the longest wait for the recorder's progress; after it the world goes on
without waiting for the recorder (a warning), as it does once the recorder's token is gone."""

DEATH_GRACE_S = 2.0
"""Lockstep: how long a robot's liveliness token is gone before the world asks whether it is there.
A process that was itself without CPU for a few seconds (stopped, or a loaded machine)
expires the others' 1 s leases from its own side once it resumes: it sees every token
vanish, and come back as the links are made again.  In lockstep the world waits for the
robot's command meanwhile (``--tick-timeout``, 5 s), so a death lands on the same tick."""

HOLD_TIMEOUT_S = 30.0
"""Longest wait for the supervisor's go at a hold tick (a restart starts a whole process)."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formations world", description=__doc__)
    p.add_argument("--run", required=True, help="the run's name (its keys live under formations/RUN/)")
    p.add_argument(
        "--mode",
        choices=["lockstep", "realtime"],
        default="lockstep",
        help="clock: lockstep waits for every agent, realtime steps on the wall clock",
    )
    p.add_argument(
        "--tick-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="lockstep: longest wait for the agents' commands of one tick (default 5 s)",
    )
    p.add_argument("--ticks", type=int, help="override the run's length in ticks")
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="realtime: sim seconds per wall second (default 1: 1/dt ticks a second)",
    )
    p.add_argument(
        "--hold-timeout",
        type=float,
        default=HOLD_TIMEOUT_S,
        metavar="S",
        help=f"lockstep: longest wait for the supervisor's go at a hold (default {HOLD_TIMEOUT_S:.0f} s; "
        "inf: wait for it, as a run driven from a script does)",
    )
    add_transport_arguments(p)
    return p


class WorldProcess:
    def __init__(
        self,
        bus: ZenohBus,
        keys: Keys,
        config: RunConfig,
        mode: str,
        tick_timeout: float,
        speed: float = 1.0,
        hold_timeout_s: float = HOLD_TIMEOUT_S,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"--speed must be > 0, got {speed}")
        self.speed = speed
        self.hold_timeout_s = None if math.isinf(hold_timeout_s) else hold_timeout_s
        self.bus, self.keys, self.config = bus, keys, config
        self.realtime = mode == "realtime"
        # what a stopped process must not lose (zenoh-ext's cache and recovery; deploy/acl.py)
        bus.keep(keys.truth(), TRUTH_CACHE)
        bus.keep(keys.sense("*"), SENSE_CACHE)
        bus.recover(keys.cmd_all())
        bus.recover(keys.progress())
        self.world = WorldNode(bus, keys, config, realtime=self.realtime)
        self.tick_timeout = tick_timeout
        self.ready = threading.Condition(bus.lock)
        self.started = threading.Event()
        self.released: set[int] = set()  # hold ticks the supervisor said go for
        self.go = threading.Condition(bus.lock)
        self.world.after_cmd = self._after_cmd
        self.timeouts = 0
        self.overruns = 0
        self.lock = bus.lock
        self._start = time.monotonic()
        self._holds: set[int] = set()
        self._timed_from = 1
        self._clock = [math.nan, math.nan]
        self.recorded = -1  # the latest truth the recorder says it has written
        self.recorder_alive = False
        self.recorder_stalled = False
        self._vanished: dict[int, int] = {}  # robot -> its vanishing's number, its death not yet confirmed
        self._vanishings = 0
        bus.subscribe(keys.control(), self._on_control)
        bus.subscribe(keys.progress(), self._on_progress)
        bus.watch_liveliness(keys.alive("robot", "*"), self._on_liveliness)
        bus.watch_liveliness(keys.alive("recorder"), self._on_recorder)

    def _on_control(self, key: str, payload: bytes) -> None:
        try:
            control = decode(payload, Control)
        except CodecError as error:
            self.world.malformed.note(key, error)
            return
        if control.action == "start":
            self.started.set()
        elif control.action == "go":
            for robot in control.gone:
                self.world.set_alive(robot, False)
            self.released.add(control.tick)
            self.go.notify_all()
        elif control.action == "hold-at" and not self.realtime:
            self._holds.add(control.tick)  # too late if the tick has begun: the supervisor sees it

    def _after_cmd(self) -> None:
        """Wake the clock once the tick's last command is in (not on every command)."""
        if self.world.ready():
            self.ready.notify_all()

    def _on_progress(self, key: str, payload: bytes) -> None:
        try:
            self.recorded = max(self.recorded, decode(payload, WorldTick).tick)
        except CodecError as error:
            self.world.malformed.note(key, error)
            return
        self.ready.notify_all()

    def _on_recorder(self, key: str, alive: bool) -> None:
        self.recorder_alive = alive
        self.ready.notify_all()

    def await_recorder(self, tick: int) -> None:
        """Wait until the recorder has written the truth of ``tick`` (or it is gone, or it made
        no progress for RECORDER_TIMEOUT_S: then never again)."""
        with self.ready:
            if self.recorder_stalled or self.recorded >= tick or not self.recorder_alive:
                return
            if not self.ready.wait_for(
                lambda: self.recorded >= tick or not self.recorder_alive, timeout=RECORDER_TIMEOUT_S
            ):
                log.warning(
                    "the recorder wrote no truth after tick %d within %.0f s: going on without it",
                    self.recorded,
                    RECORDER_TIMEOUT_S,
                )
                self.recorder_stalled = True

    def _hold(self, tick: int) -> None:
        """Lockstep: wait before ``tick`` until the supervisor has applied its process faults."""
        self.bus.publish(self.keys.control(), encode(Control(action="hold", tick=tick)))
        with self.go:
            if not self.go.wait_for(lambda: tick in self.released, timeout=self.hold_timeout_s):
                log.warning("tick %d: no go from the supervisor within %.0f s; going on", tick, self.hold_timeout_s)

    def _on_liveliness(self, key: str, alive: bool) -> None:
        """A robot's token appeared (it is alive at once) or vanished: in lockstep it dies once
        that is confirmed, DEATH_GRACE_S later (``_confirm_death``); in realtime at once."""
        try:
            robot = int(key.rsplit("/", 1)[1])
        except ValueError:
            return
        if robot not in self.world.index:
            return
        if alive or self.realtime:  # realtime: a silent robot stops at once (it is waited for by no one)
            if not alive:
                log.warning("robot %d is gone: it stops", robot)
            self._vanished.pop(robot, None)
            self.world.set_alive(robot, alive)
            self.ready.notify_all()
        elif robot not in self._vanished:
            self._vanishings += 1
            self._vanished[robot] = self._vanishings
            timer = threading.Timer(DEATH_GRACE_S, self._confirm_death, (robot, key, self._vanishings))
            timer.daemon = True
            timer.start()

    def _confirm_death(self, robot: int, key: str, vanishing: int) -> None:
        """A robot whose token vanished DEATH_GRACE_S ago is dead unless it came back meanwhile
        or a liveliness query still finds its token."""
        present = self.bus.token_present(key)  # outside the lock: the bus's callbacks go on
        with self.lock:
            if self._vanished.get(robot) != vanishing:
                return  # it came back (and may have vanished again since)
            del self._vanished[robot]
            if present:
                return
            log.warning("robot %d is gone: it stops", robot)
            self.world.set_alive(robot, False)
            self.ready.notify_all()

    def _await_commands(self, tick: int, timeout_s: float, what: str = "tick") -> None:
        """Wait until every live agent has answered ``tick``; a timeout is counted and logged."""
        with self.ready:
            if not self.ready.wait_for(self.world.ready, timeout=timeout_s):
                self.timeouts += 1
                log.warning("%s %d: not every agent answered within %.1f s", what, tick, timeout_s)

    # --- world/ticks.py's Pacer -------------------------------------------------

    def hold(self, tick: int) -> None:
        if not self.realtime:
            self.await_recorder(tick - RECORDER_WINDOW)
        if tick in self._holds:
            self._hold(tick)

    def await_commands(self, tick: int, last: bool) -> None:
        now = time.monotonic()
        self._clock[1] = now
        if tick == self._timed_from:
            self._clock[0] = now
        dt = self.config.dt / self.speed
        if last:  # let the agents answer the last tick too, then end
            with self.ready:
                self.ready.wait_for(self.world.ready, timeout=min(1.0, self.tick_timeout))
        elif self.realtime and tick < WARMUP_TICKS:
            # warm-up: the first ticks run in lockstep, and the wall clock starts after them,
            # so that the start-up of many processes (routes being built, code still cold,
            # the first leader states) does not count as missed deadlines
            self._await_commands(tick, self.tick_timeout, "warm-up tick")
            self._start = time.monotonic() - (tick + 1) * dt
        elif self.realtime:
            delay = self._start + (tick + 1) * dt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5 * dt:
                self.overruns += 1
        else:
            self._await_commands(tick, self.tick_timeout)

    def after(self, tick: int) -> None:
        """Nothing between two ticks."""

    def finished(self) -> None:
        """The end is published by ``run``."""

    def run(self, ticks: int) -> None:
        """Run the clock through tick ``ticks``, then publish ``run/control`` end."""
        self._start = time.monotonic()
        self._holds |= set(self.config.hold_ticks) if not self.realtime else set()
        self._timed_from = WARMUP_TICKS if self.realtime else 1
        self._clock = [math.nan, math.nan]  # begin of tick timed_from, begin of the latest tick
        run_ticks(self.world, ticks, self)
        span = self._clock[1] - self._clock[0]  # NaN when the run never reached timed_from
        timed_from = self._timed_from
        self.bus.publish(
            self.keys.control(),
            encode(
                Control(
                    action="end",
                    tick=ticks,
                    missed=self.world.missed,
                    overruns=self.overruns,
                    timeouts=self.timeouts,
                    clock_hz=(ticks - timed_from) / span if span > 0 else 0.0,
                )
            ),
        )


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="world: %(message)s")
    keys = Keys(args.run)
    bus = ZenohBus(config_from_args(args))
    try:
        config = decode(bus.fetch(keys.run_config()), RunConfig)
        process = WorldProcess(bus, keys, config, args.mode, args.tick_timeout, args.speed, args.hold_timeout)
        bus.go_live(keys.alive("world"), mesh_peers(args, len(config.robots)))
        while not process.started.wait(0.5):
            pass
        ticks = args.ticks if args.ticks is not None else config.ticks
        process.run(ticks)
        process.await_recorder(ticks)
        # the links stay open until the recorder has gone (it goes once it has the last truth):
        # as peers, closing them at once lost the last truths in 2 of 3 16-robot runs
        if not bus.await_gone(keys.alive("recorder"), RECORDER_WAIT_S):
            log.warning("the recorder was still there %.0f s after the end", RECORDER_WAIT_S)
        if process.world.missed:
            log.info("%d robot-ticks without a fresh command", process.world.missed)
    except (TimeoutError, CodecError, ValueError) as error:
        print(f"world: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
