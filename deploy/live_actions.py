"""The actions a script (or ``formations ctl``) applies to a running team, as the schedule's messages.

A formation switch and a target move are the team commands a scenario's phases send
(protocol.messages.TeamCommand), effective on the tick after the one the world holds at;
kill, freeze, resume and restart are the process faults of its [[process_fault]] tables,
applied while the world holds before a tick (lockstep) or at once (realtime); a link change
is a [[fault]] table whose window starts on the tick after (``from_s``), or the end of the
windows of a link's rules there (``until_s``), sent to the agents as the run's whole set of
rules (protocol.messages.LinkCommand).  So a live action and the same action written into
the scenario file are the same message on the same tick, and are logged to /events and
recorded alike.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from agents.formations import CATALOGUE, validate_team
from deploy.scenario import PROCESS_ACTIONS, ProcessFault, Scenario, ScenarioError
from protocol.faults import FOREVER, FaultRule
from protocol.messages import LinkCommand, Relation, RobotSpec, RunConfig, TeamCommand, Truth


class Target(Protocol):
    """What a live action acts on: the supervisor of a distributed run, or an in-process run's
    driver (deploy/live_inprocess.py)."""

    tick: int
    config: RunConfig
    commands: int
    link_faults: list[FaultRule]
    """The run's link faults as the agents hold them (the file's, then every live change)."""
    link_commands: int

    def event(self, text: str, level: str = "info") -> None: ...

    def team_command(self, command: TeamCommand) -> None: ...

    def link_command(self, command: LinkCommand) -> None: ...

    def process_fault(self, fault: ProcessFault) -> None: ...

    def join_robot(self, action: AddRobot) -> int: ...

    def has_robot(self, robot: int) -> bool: ...


DEFAULT_GAP_M = 0.5
"""A switch's gap d between bodies when none is given: a [[phase]] table's default."""


@dataclass
class LiveAction:
    """One action, applied by the supervisor's loop; ``done`` is set once it is (or failed)."""

    done: threading.Event = field(default_factory=threading.Event, init=False)
    t_s: float | None = field(default=None, init=False)
    """The sim time it takes effect at."""
    error: str | None = field(default=None, init=False)
    on_done: Callable[[LiveAction], None] | None = field(default=None, init=False)
    """Called once applied (``formations ctl``'s answer)."""
    at_tick: int | None = field(default=None, init=False)
    """Apply it at the hold before this tick (``formations ctl --at``; lockstep), else at once."""
    hold_asked: bool = field(default=False, init=False)
    """The world was asked to hold before ``at_tick``."""

    def apply(self, supervisor: Target) -> None:
        try:
            self.t_s = self.perform(supervisor)
        except Exception as error:  # noqa: BLE001 - reported to the script that asked
            self.error = str(error)
        finally:
            self.done.set()
            if self.on_done is not None:
                self.on_done(self)

    def fail(self, error: str) -> None:
        """Never applied: ``error`` says why."""
        self.error = error
        self.done.set()
        if self.on_done is not None:
            self.on_done(self)

    def perform(self, supervisor: Target) -> float:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    sent_ahead = True
    """A message to the agents (a team or link command) with its tick in it: with ``at_tick`` it
    goes out at once, long before its tick, as a scenario's schedule does (a process fault
    waits for the hold before ``at_tick``)."""

    def now_tick(self, supervisor: Target) -> int:
        """The tick the world holds before when it is applied (``at_tick`` if stated)."""
        return supervisor.tick if self.at_tick is None else self.at_tick


@dataclass
class Switch(LiveAction):
    """A formation switch from the next tick on: the relations a [[phase]] table would give."""

    formation: str = "line"
    relations: tuple[Relation, ...] = ()

    def perform(self, supervisor: Target) -> float:
        tick = self.now_tick(supervisor) + 1
        t_s = round(tick * supervisor.config.dt, 9)
        seq = supervisor.commands + 1
        supervisor.event(f"live: switch to {self.formation} at t = {t_s:g} s (team command {seq})")
        supervisor.team_command(
            TeamCommand(seq=seq, tick=tick, t_s=t_s, formation=self.formation, relations=list(self.relations))
        )
        return t_s

    def describe(self) -> str:
        return f"switch to {self.formation}"


@dataclass
class MoveTarget(LiveAction):
    """The team's target moved, from the next tick on."""

    x: float = 0.0
    y: float = 0.0

    def perform(self, supervisor: Target) -> float:
        xmin, ymin, xmax, ymax = supervisor.config.world.bounds
        if not (xmin <= self.x <= xmax and ymin <= self.y <= ymax):
            raise ScenarioError(
                f"move_target: ({self.x:g}, {self.y:g}) is outside the arena {list(supervisor.config.world.bounds)}"
            )
        tick = self.now_tick(supervisor) + 1
        t_s = round(tick * supervisor.config.dt, 9)
        seq = supervisor.commands + 1
        supervisor.event(f"live: target to ({self.x:g}, {self.y:g}) at t = {t_s:g} s (team command {seq})")
        supervisor.team_command(TeamCommand(seq=seq, tick=tick, t_s=t_s, target=(self.x, self.y)))
        return t_s

    def describe(self) -> str:
        return f"move the target to ({self.x:g}, {self.y:g})"


LINK_FIELDS = ("drop", "latency", "jitter", "burst_enter", "burst_exit", "duplicate", "reorder")
"""What a link fault sets (a [[fault]] table's fields but its link and its window)."""


def _send_links(supervisor: Target, faults: list[FaultRule], tick: int, t_s: float) -> None:
    seq = supervisor.link_commands + 1
    supervisor.link_command(LinkCommand(seq=seq, tick=tick, t_s=t_s, faults=faults))


@dataclass
class SetLink(LiveAction):
    """A link fault on sender -> receiver from the next tick on (to ``until_s``, or the end):
    a [[fault]] table with ``from_s`` that tick's time, added to the run's."""

    sender: str = "*"
    receiver: str = "*"
    values: Mapping[str, float] = field(default_factory=dict)
    until_s: float | None = None

    def perform(self, supervisor: Target) -> float:
        tick = self.now_tick(supervisor) + 1
        t_s = round(tick * supervisor.config.dt, 9)
        try:
            rule = FaultRule(
                sender=self.sender,
                receiver=self.receiver,
                from_s=t_s,
                until_s=FOREVER if self.until_s is None else self.until_s,
                **self.values,
            )
        except ValueError as error:
            raise ScenarioError(f"set_link: {error}") from None
        supervisor.event(f"live: link fault {rule.describe()}")
        supervisor.link_faults.append(rule)
        _send_links(supervisor, list(supervisor.link_faults), tick, t_s)
        return t_s

    def describe(self) -> str:
        return f"link fault robot {self.sender} -> robot {self.receiver}"


@dataclass
class RestoreLink(LiveAction):
    """Every link fault rule on exactly sender -> receiver (the file's and live ones) ends on
    the next tick: its ``until_s`` becomes that tick's time."""

    sender: str = "*"
    receiver: str = "*"

    def perform(self, supervisor: Target) -> float:
        tick = self.now_tick(supervisor) + 1
        t_s = round(tick * supervisor.config.dt, 9)
        ended = 0
        faults: list[FaultRule] = []
        for rule in supervisor.link_faults:
            if (rule.sender, rule.receiver) == (self.sender, self.receiver) and rule.until_s > t_s:
                ended += 1
                if rule.from_s >= t_s:
                    continue  # it never acts
                rule = dataclasses.replace(rule, until_s=t_s)
            faults.append(rule)
        if not ended:
            raise ScenarioError(
                f"restore_link: no link fault on robot {self.sender} -> robot {self.receiver} acts after t = {t_s:g} s"
            )
        supervisor.event(
            f"live: link robot {self.sender} -> robot {self.receiver} restored at t = {t_s:g} s ({ended} rule(s) end)"
        )
        supervisor.link_faults[:] = faults
        _send_links(supervisor, list(faults), tick, t_s)
        return t_s

    def describe(self) -> str:
        return f"restore link robot {self.sender} -> robot {self.receiver}"


@dataclass
class ProcessAction(LiveAction):
    """kill, freeze, resume or restart a robot's process, as a [[process_fault]] would."""

    robot: int = 0
    action: str = "kill"
    sent_ahead = False

    def perform(self, supervisor: Target) -> float:
        if self.action not in PROCESS_ACTIONS:
            raise ScenarioError(f"unknown process action {self.action!r}: one of {', '.join(PROCESS_ACTIONS)}")
        if not supervisor.has_robot(self.robot):
            raise ScenarioError(f"no robot {self.robot} in this run")
        t_s = round(self.now_tick(supervisor) * supervisor.config.dt, 9)
        supervisor.event(f"live: {self.action} robot {self.robot} at t = {t_s:g} s")
        supervisor.process_fault(ProcessFault(self.robot, t_s, self.action))
        return t_s

    def describe(self) -> str:
        return f"{self.action} robot {self.robot}"


@dataclass
class AddRobot(LiveAction):
    """A robot that is not in the scenario joins the team before the tick the world holds at, at
    (x, y, phi), following ``follows`` (default: the highest-numbered live robot) in a column at
    gap ``d`` until a switch names it; ``robot`` is the id it gets (one more than the largest)."""

    x: float = 0.0
    y: float = 0.0
    phi: float = 0.0
    follows: int | None = None
    d: float = DEFAULT_GAP_M
    robot: int | None = field(default=None, init=False)
    tick: int | None = field(default=None, init=False)
    """The tick its body joins on (the held one; realtime: the next after the latest published)."""
    sent_ahead = False

    def perform(self, supervisor: Target) -> float:
        self.robot = supervisor.join_robot(self)
        tick = self.now_tick(supervisor) if self.tick is None else self.tick
        return round(tick * supervisor.config.dt, 9)

    def describe(self) -> str:
        who = "a robot" if self.robot is None else f"robot {self.robot}"
        return f"add {who} at ({self.x:g}, {self.y:g})"


def truth_bodies(
    truth: Truth | None, robots: Sequence[RobotSpec], radius: float
) -> list[tuple[int, float, float, float]]:
    """Every body (id, x, y, radius) as ``truth`` has it (the run's config's start poses for a
    robot it leaves out; ``radius`` for one the config lacks). In-process and distributed runs
    check a new robot's spot against the same truth: the latest the script has (in lockstep,
    held before tick k, that of tick k - 2), so the same add is taken or refused in both."""
    bodies = {r.id: (r.id, r.x, r.y, r.radius) for r in robots}
    for r in truth.robots if truth is not None else []:
        bodies[r.id] = (r.id, r.x, r.y, bodies[r.id][3] if r.id in bodies else radius)
    return list(bodies.values())


def check_spot(
    action: AddRobot, radius: float, bounds: Sequence[float], bodies: Sequence[tuple[int, float, float, float]]
) -> None:
    """ScenarioError unless a body of ``radius`` at (action.x, action.y) is inside the arena
    ``bounds`` and clear of every one of ``bodies`` (id, x, y, radius)."""
    xmin, ymin, xmax, ymax = bounds
    x, y = action.x, action.y
    if not (xmin + radius <= x <= xmax - radius and ymin + radius <= y <= ymax - radius):
        raise ScenarioError(f"add_robot: ({x:g}, {y:g}) is outside the arena {[xmin, ymin, xmax, ymax]}")
    for other, ox, oy, other_radius in bodies:
        if math.hypot(ox - x, oy - y) - other_radius - radius < 0:
            raise ScenarioError(f"add_robot: ({x:g}, {y:g}) overlaps robot {other}: give a free spot")


def formation_relations(
    formation: str,
    team: Sequence[int],
    radius: float,
    d: float = DEFAULT_GAP_M,
    **shape: Any,
) -> tuple[Relation, ...]:
    """The catalogue's ``formation`` over the robots ``team`` (in that order: the first leads),
    as a [[phase]] table's ``formation`` gives it for a team of that size; ScenarioError if the
    formation is unknown or its shape is not one."""
    if formation not in CATALOGUE:
        raise ScenarioError(f"unknown formation {formation!r}: one of {', '.join(sorted(CATALOGUE))}")
    ids = list(team)
    if len(set(ids)) != len(ids) or not ids:
        raise ScenarioError(f"switch: the robots must be distinct and at least one, got {ids}")
    try:
        relations = CATALOGUE[formation](len(ids), d, radius, **shape)
        validate_team(relations, {i: radius for i in range(len(ids))})
    except (TypeError, ValueError) as error:
        raise ScenarioError(f"switch to {formation}: {error}") from None
    return tuple(
        sorted(
            (
                Relation(
                    robot=ids[r.robot],
                    leader=None if r.leader is None else ids[r.leader],
                    kind=r.kind,
                    d=r.d,
                    theta=r.theta,
                    side=r.side,
                )
                for r in relations
            ),
            key=lambda r: r.robot,
        )
    )


def action_from_request(request: Mapping[str, Any], robots: Sequence[int], radius: float) -> LiveAction:
    """A live action from its JSON form (``formations ctl``): ``{"action": "kill", "robot": 0}``,
    ``{"action": "switch", "formation": "line", "robots": [1, 2], "d": 0.5}``,
    ``{"action": "target", "x": 1.0, "y": 2.0}``, ``{"action": "add", "x": -3.0, "y": 0.0,
    "heading_deg": 0.0, "follows": 3, "d": 0.5}``, ``{"action": "link", "sender": "0", "receiver":
    "1", "drop": 1.0}`` (``"restore": true`` ends that link's rules); ScenarioError for anything else."""
    action = request.get("action")
    try:
        if action in PROCESS_ACTIONS:
            return ProcessAction(robot=int(request["robot"]), action=str(action))
        if action == "switch":
            team = [int(r) for r in request.get("robots") or robots]
            d = float(request.get("d", DEFAULT_GAP_M))
            return Switch(
                formation=str(request["formation"]),
                relations=formation_relations(str(request["formation"]), team, radius, d),
            )
        if action == "target":
            return MoveTarget(x=float(request["x"]), y=float(request["y"]))
        if action == "add":
            follows = request.get("follows")
            return AddRobot(
                x=float(request["x"]),
                y=float(request["y"]),
                phi=math.radians(float(request.get("heading_deg", 0.0))),
                follows=None if follows is None else int(follows),
                d=float(request.get("d", DEFAULT_GAP_M)),
            )
        if action == "link":
            sender, receiver = str(request.get("sender", "*")), str(request.get("receiver", "*"))
            if request.get("restore"):
                return RestoreLink(sender=sender, receiver=receiver)
            values = {k: float(request[k]) for k in LINK_FIELDS if request.get(k) is not None}
            until = request.get("until_s")
            return SetLink(
                sender=sender, receiver=receiver, values=values, until_s=None if until is None else float(until)
            )
    except (KeyError, TypeError, ValueError) as error:
        if isinstance(error, ScenarioError):
            raise
        raise ScenarioError(f"{action}: a malformed request ({error!r})") from None
    known = ", ".join([*PROCESS_ACTIONS, "switch", "target", "add", "link"])
    raise ScenarioError(f"unknown action {action!r}: one of {known}")


class Actions:
    """The live actions of a driven run, each one ``LiveAction`` handed to ``_act``, which
    applies it and returns the sim time it takes effect at."""

    scenario: Scenario

    def _act(self, action: LiveAction) -> float:
        raise NotImplementedError

    def switch(self, formation: str, robots: Sequence[int] | None = None, d: float = 0.5, **shape: Any) -> float:
        """Switch the team (or ``robots``, in that order: the first leads) to a catalogue
        formation from the next tick on; ``shape``: its side, theta or order. Returns the
        sim time it takes effect at."""
        team = list(robots) if robots is not None else [r.id for r in self.scenario.robots]
        relations = formation_relations(formation, team, self.scenario.robots[0].radius, d, **shape)
        return self._act(Switch(formation=formation, relations=relations))

    def move_target(self, x: float, y: float) -> float:
        """Move the team leader's target to (x, y) from the next tick on."""
        return self._act(MoveTarget(x=x, y=y))

    def set_link(
        self,
        sender: int | str = "*",
        receiver: int | str = "*",
        *,
        drop: float = 0.0,
        latency: float = 0.0,
        jitter: float = 0.0,
        burst_enter: float = 0.0,
        burst_exit: float = 1.0,
        duplicate: float = 0.0,
        reorder: float = 0.0,
        until_s: float | None = None,
    ) -> float:
        """A link fault on the leader links ``sender`` -> ``receiver`` (robot ids, ``*``
        wildcards) from the next tick on, to ``until_s`` (or the end): the [[fault]] table with
        these fields and ``from_s`` the returned time (latency and jitter in ticks in lockstep,
        ms in realtime; ``drop=1`` cuts the link). Returns the sim time it takes effect at."""
        values = {
            "drop": drop,
            "latency": latency,
            "jitter": jitter,
            "burst_enter": burst_enter,
            "burst_exit": burst_exit,
            "duplicate": duplicate,
            "reorder": reorder,
        }
        return self._act(SetLink(sender=str(sender), receiver=str(receiver), values=values, until_s=until_s))

    def restore_link(self, sender: int | str = "*", receiver: int | str = "*") -> float:
        """End every link fault rule on exactly ``sender`` -> ``receiver`` on the next tick (as
        if its [[fault]] table's ``until_s`` were the returned time)."""
        return self._act(RestoreLink(sender=str(sender), receiver=str(receiver)))

    def add_robot(
        self, x: float, y: float, heading_deg: float = 0.0, *, follows: int | None = None, d: float = DEFAULT_GAP_M
    ) -> int:
        """A robot that is not in the scenario joins the team at (x, y) with that heading, before
        the tick the run holds at (realtime: on the next tick), following robot ``follows``
        (default: the highest-numbered live one) in a column at gap ``d`` until a switch names
        it. Returns its robot id (one more than the largest). A distributed run has
        ``spare_robots`` ids to give; a SupervisorError once they are used."""
        action = AddRobot(x=x, y=y, phi=math.radians(heading_deg), follows=follows, d=d)
        self._act(action)
        assert action.robot is not None
        return action.robot

    def kill(self, robot: int) -> float:
        """SIGKILL robot ``robot``'s process, before the tick the world holds at."""
        return self._act(ProcessAction(robot=robot, action="kill"))

    def freeze(self, robot: int) -> float:
        """SIGSTOP robot ``robot``'s process (refused in-process: a SupervisorError)."""
        return self._act(ProcessAction(robot=robot, action="freeze"))

    def resume(self, robot: int) -> float:
        """SIGCONT a frozen robot's process (refused in-process)."""
        return self._act(ProcessAction(robot=robot, action="resume"))

    def restart(self, robot: int) -> float:
        """Kill robot ``robot``'s process if it runs and start a new one (refused in-process)."""
        return self._act(ProcessAction(robot=robot, action="restart"))
