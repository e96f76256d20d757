"""An in-process run driven from a script: ``formations.start(scenario, mode="inprocess")``.

The run's one tick loop (world/ticks.py) goes on in a thread and calls back before every
tick (deploy/inprocess.py's ``hold``); there the script's live actions are applied (the same
team commands as a driven lockstep run's), and the loop waits until the script's ``step``
lets it go.  One process, so a kill closes the robot's agent and tells the world and the
other agents at once; freeze, resume and restart are for separate processes (lockstep).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

import msgspec

from agents.controller import followers_by_leader
from agents.node import AgentNode
from agents.params import Params
from agents.step import receive_command
from deploy.inprocess import InProcessTeam
from deploy.live_actions import Actions, AddRobot, LiveAction, check_spot, truth_bodies
from deploy.results import Result, from_recording
from deploy.runconfig import run_config, schedule
from deploy.runner import RunResult, default_out, run_metadata, run_scenario
from deploy.scenario import ProcessFault, Scenario, ScenarioError
from deploy.supervisor import SupervisorError
from protocol.codec import CodecError, decode, encode
from protocol.messages import Event, LinkCommand, Relation, RobotSpec, TeamCommand, Truth
from recording.paths import claim

ACTION_TIMEOUT_S = 60.0


class InProcessLiveRun(Actions):
    """A running in-process team, driven from this thread (``formations.start(mode="inprocess")``)."""

    def __init__(
        self, scenario: Scenario, params: Params, out: Path | None = None, paper_literal: bool = False
    ) -> None:
        self.scenario, self.params, self.mode = scenario, params, "inprocess"
        self.paper_literal = paper_literal
        self.out = claim(out or default_out(scenario), suffix_if_taken=out is None)
        self.out.unlink()  # claimed to check it; the recorder creates it
        self.config = run_config(scenario, "inprocess", params, run_metadata(scenario, "inprocess", paper_literal))
        self.commands = len(schedule(scenario))
        self.link_faults = list(self.config.faults)
        self.link_commands = 0
        self.tick = 0
        self.changed = threading.Condition()
        self.go_before: int | None = 0
        self.holding: int | None = None
        self.finished = False
        self.actions: list[LiveAction] = []
        self.joined: list[AgentNode] = []
        """Agents of robots that joined live (add_robot)."""
        self.killed: set[int] = set()
        self._team: InProcessTeam | None = None
        self._latest: bytes | None = None
        self._failure: BaseException | None = None
        self._done: RunResult | None = None
        self._result: Result | None = None
        self._thread = threading.Thread(target=self._loop, name="formations-inprocess", daemon=True)

    # --- the run's thread ---------------------------------------------------------

    def _loop(self) -> None:
        try:
            self._done = run_scenario(
                self.scenario, self.params, out=self.out, paper_literal=self.paper_literal, hold=self._hold
            )
        except BaseException as error:  # noqa: BLE001 - handed to the script's thread
            self._failure = error
        finally:
            for agent in self.joined:
                agent.close()
            with self.changed:
                self.finished = True
                self.changed.notify_all()

    def _hold(self, tick: int, team: InProcessTeam) -> None:
        if self._team is None:
            self._team = team
            team.bus.subscribe(team.keys.truth(), lambda key, payload: setattr(self, "_latest", payload))
        with self.changed:
            self.tick, self.holding = tick, tick
            self.changed.notify_all()
            while True:
                actions, self.actions = self.actions, []
                for action in actions:
                    action.apply(self)
                if actions:
                    self.changed.notify_all()
                if self.go_before is None or tick < self.go_before:
                    break
                self.changed.wait()
            self.holding = None

    # --- what live actions act on (deploy/live_actions.py's Target) ------------------

    def event(self, text: str, level: str = "info") -> None:
        assert self._team is not None
        team = self._team
        team.bus.publish(team.keys.event(), encode(Event(t_s=self.tick * self.config.dt, text=text, level=level)))  # type: ignore[arg-type]

    def team_command(self, command: TeamCommand) -> None:
        assert self._team is not None
        self.commands = max(self.commands, command.seq)
        self._team.bus.publish(self._team.keys.team_command(), encode(command))

    def link_command(self, command: LinkCommand) -> None:
        assert self._team is not None
        self.link_commands = max(self.link_commands, command.seq)
        self._team.bus.publish(self._team.keys.team_link(), encode(command))

    def has_robot(self, robot: int) -> bool:
        return any(r.id == robot for r in self.config.robots)

    def _agents(self) -> list[AgentNode]:
        assert self._team is not None
        return [*self._team.agents, *self.joined]

    def process_fault(self, fault: ProcessFault) -> None:
        if fault.action != "kill":
            raise ScenarioError(f"{fault.action}: for separate processes: start the run with mode='lockstep'")
        assert self._team is not None
        team = self._team
        agent = next(a for a in self._agents() if a.id == fault.robot)
        agent.close()
        self.killed.add(fault.robot)
        team.world.set_alive(fault.robot, False)
        for other in self._agents():
            if other is not agent:
                other.on_liveliness(fault.robot, False)
        self.event(f"killed agent {fault.robot} (in-process)", "warning")

    def join_robot(self, action: AddRobot) -> int:
        """A new agent and body (deploy/live_actions.py's AddRobot): every agent learns its
        radius and its relation at once; it starts with the team's relations, pending commands,
        link faults and losses as a live agent holds them."""
        assert self._team is not None
        team, world = self._team, self._team.world
        live = [a for a in self._agents() if a.id not in self.killed]
        radius = self.scenario.robots[0].radius
        robots = [
            RobotSpec(
                id=rid,
                radius=float(world.radii[i]),
                x=float(world.poses[i, 0]),
                y=float(world.poses[i, 1]),
                phi=float(world.poses[i, 2]),
            )
            for i, rid in enumerate(world.ids)
        ]
        check_spot(action, radius, self.config.world.bounds, truth_bodies(self.truth(), robots, radius))
        leader = action.follows if action.follows is not None else max(a.id for a in live)
        if leader not in {a.id for a in live}:
            raise ScenarioError(f"add_robot: no live robot {leader} to follow")
        robot = max(world.ids) + 1
        relation = Relation(robot=robot, leader=leader, kind="column", d=action.d)
        reference = live[0]
        relations = {**reference.state.team, robot: relation}
        for agent in self._agents():
            agent.p = dataclasses.replace(agent.p, radii={**agent.p.radii, robot: radius})
            mine = {**agent.state.team, robot: relation}
            agent.state = msgspec.structs.replace(
                agent.state, team=mine, followers=followers_by_leader(mine.values(), agent.p.radii)
            )
        robots.append(RobotSpec(id=robot, radius=radius, x=action.x, y=action.y, phi=action.phi))
        config = msgspec.structs.replace(world.config, robots=robots, relations=list(relations.values()))
        node = AgentNode(team.bus, team.keys, robot, config, self.params)
        node.p = dataclasses.replace(node.p, faults=reference.p.faults)
        for command in reference.state.pending:
            node.state = receive_command(node.state, command, node.p)
        node.state = msgspec.structs.replace(
            node.state,
            seen_commands=node.state.seen_commands | reference.state.seen_commands,
            command_seq=reference.state.command_seq,
            gone=reference.state.gone,
        )
        node.adopt_link_seq(reference)
        world.add_body(robot, radius, action.x, action.y, action.phi)
        self.joined.append(node)
        # the distributed run's join (deploy/supervisor.py): the recorder learns the robot's
        # channels and writes the team with it; the world and the agents hold it already
        self.team_command(
            TeamCommand(
                seq=self.commands + 1,
                tick=self.tick,
                t_s=round(self.tick * self.config.dt, 9),
                relations=[relation],
                joins=[robots[-1]],
            )
        )
        self.event(
            f"live: robot {robot} joins at ({action.x:g}, {action.y:g}), following robot {leader} "
            f"(column, d = {action.d:g} m)"
        )
        return robot

    # --- the script's side -----------------------------------------------------------

    def __enter__(self) -> InProcessLiveRun:
        self._thread.start()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        if kind is None:
            self.finish()

    def _raise_failure(self) -> None:
        if self._failure is not None:
            raise SupervisorError(f"the run failed: {self._failure}") from self._failure

    def _wait(self, done: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + ACTION_TIMEOUT_S
        with self.changed:
            while not done() and not self.finished:
                if time.monotonic() > deadline:
                    raise SupervisorError(f"{what}: the run made no progress for {ACTION_TIMEOUT_S:.0f} s")
                self.changed.wait(0.1)
        self._raise_failure()

    @property
    def ticks(self) -> int:
        return self.scenario.ticks

    @property
    def t_s(self) -> float:
        return self.tick * self.config.dt

    def step(self, n: int = 1) -> int:
        """Run ``n`` ticks and hold again; returns the tick the run holds before."""
        if n < 0:
            raise ValueError(f"step: n must be >= 0, got {n}")
        self._wait(lambda: self.holding is not None, "the first hold")
        target = min(self.ticks, self.tick + n)
        with self.changed:
            self.go_before = target
            self.changed.notify_all()
        self._wait(lambda: self.holding == target, f"step to tick {target}")
        return self.tick

    def wait_until(self, t_s: float) -> int:
        self._wait(lambda: self.holding is not None, "the first hold")
        return self.step(max(0, min(self.ticks, self.scenario.tick_of(t_s)) - self.tick))

    def truth(self) -> Truth | None:
        payload = self._latest
        if payload is None:
            return None
        try:
            return decode(payload, Truth)
        except CodecError:
            return None

    def _act(self, action: LiveAction) -> float:
        self._wait(lambda: self.holding is not None, "the first hold")
        with self.changed:
            if self.finished:
                raise SupervisorError(f"{action.describe()}: the run is over")
            self.actions.append(action)
            self.changed.notify_all()
        if not action.done.wait(ACTION_TIMEOUT_S):
            raise SupervisorError(f"{action.describe()}: not applied within {ACTION_TIMEOUT_S:.0f} s")
        if action.error is not None:
            raise SupervisorError(f"{action.describe()}: {action.error}")
        assert action.t_s is not None
        return action.t_s

    def finish(self) -> Result:
        if self._result is not None:
            return self._result
        with self.changed:
            self.go_before = None
            self.changed.notify_all()
        self._thread.join()
        self._raise_failure()
        assert self._done is not None
        self._result = from_recording(self.out, self._done.summary)
        return self._result

    @property
    def result(self) -> Result:
        if self._result is None:
            raise RuntimeError("the run has not finished: call finish() or leave the with block")
        return self._result
