"""The in-process run: world, agents and observers on one InProcessBus, in lockstep.

The reference run of design.md section 4: deterministic for a given scenario
and seed, whatever the machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from types import SimpleNamespace

from agents.node import AgentNode
from agents.params import Params
from deploy.runconfig import run_config, schedule
from deploy.scenario import Scenario
from deploy.summary import link_totals
from protocol.bus import InProcessBus
from protocol.codec import encode
from protocol.keys import Keys
from protocol.messages import RunConfig
from recording.truth_log import TruthLog
from world.node import WorldNode
from world.ticks import run_ticks

Progress = Callable[[int, int], None]
Hold = Callable[[int, "InProcessTeam"], None]
"""Called before every tick with the run's team (a run driven from a script, deploy/live_inprocess.py)."""


@dataclass
class InProcessTeam:
    """What an in-process run is made of: its bus, keys, world and agents (in id order)."""

    bus: InProcessBus
    keys: Keys
    world: WorldNode
    agents: list[AgentNode]


@dataclass
class RunOutput:
    truth: TruthLog
    ticks: int
    wall_s: float
    messages: int
    links: dict[str, int]
    applied: list[int]
    """Each robot's last applied team command (seq)."""


class LockstepError(RuntimeError):
    """An agent did not answer within a tick on the in-process bus (a bug, never a timing)."""


class InProcessPacer:
    """world/ticks.py's waits on one in-process bus: a tick's commands are in once it is pumped."""

    lock = nullcontext()

    def __init__(
        self,
        bus: InProcessBus,
        world: WorldNode,
        ticks: int,
        progress: Progress | None,
        between_ticks: Callable[[], None] | None,
        team: InProcessTeam | None = None,
        hold: Hold | None = None,
    ) -> None:
        self.bus, self.world, self.ticks = bus, world, ticks
        self.progress, self.between_ticks = progress, between_ticks
        self.team, self._hold = team, hold

    def hold(self, tick: int) -> None:
        """A driven run's hook; scheduled process faults are for separate processes."""
        if self._hold is not None and self.team is not None:
            self._hold(tick, self.team)

    def await_commands(self, tick: int, last: bool) -> None:
        self.bus.pump()
        if not last and not self.world.ready():
            raise LockstepError(f"tick {tick}: not every agent sent its cmd")

    def after(self, tick: int) -> None:
        if self.progress is not None and tick % 200 == 0:
            self.progress(tick, self.ticks)
        if self.between_ticks is not None:
            self.between_ticks()

    def finished(self) -> None:
        self.bus.pump()


def run_inprocess(
    scenario: Scenario,
    params: Params,
    run: str = "inprocess",
    progress: Progress | None = None,
    attach: Callable[[InProcessBus, Keys], None] | None = None,
    config: RunConfig | None = None,
    between_ticks: Callable[[], None] | None = None,
    hold: Hold | None = None,
) -> RunOutput:
    """Run ``scenario`` to its end on one in-process bus; ``attach`` adds observers;
    ``between_ticks`` is called after every tick (it may raise to stop the run there);
    ``hold`` before every tick, with the team (a run driven from a script)."""
    bus = InProcessBus()
    keys = Keys(run)
    config = config or run_config(scenario, run, params)
    truth = TruthLog(bus, keys)
    if attach is not None:
        attach(bus, keys)
    world = WorldNode(bus, keys, config)
    agents = [AgentNode(bus, keys, r.id, config, params) for r in config.robots]
    ticks = scenario.ticks
    # the whole schedule goes out before tick 0, as the supervisor does: each command
    # takes effect at its tick, and followers subscribe to future leaders in advance
    for command in schedule(scenario):
        bus.publish(keys.team_command(), encode(command))
    started = time.perf_counter()
    try:
        team = InProcessTeam(bus, keys, world, agents)
        run_ticks(world, ticks, InProcessPacer(bus, world, ticks, progress, between_ticks, team, hold))
    finally:
        wall_s = time.perf_counter() - started
        for agent in agents:
            agent.close()
        world.close()
        bus.pump()  # their last reports (malformed input) to the observers
    counters = [SimpleNamespace(**a.counters()) for a in agents]
    return RunOutput(
        truth=truth,
        ticks=ticks,
        wall_s=wall_s,
        messages=bus.delivered,
        links=link_totals(counters),
        applied=[a.state.command_seq for a in agents],
    )
