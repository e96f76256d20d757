"""One robot's agent as pure functions of (state, inputs, params, rng), Gymnasium's functional shape.

``agent_step`` decides one tick: it looks at the leader's link, applies the
leader-loss policy and calls the controller's ``decide``.  The ``receive_*``
functions fold a team command or a liveliness change into the state.  The
state is a frozen record; the only mutable parts are the leader links it
owns (their delivery buffers), so a state is used by one node and an old one
is dropped once a new one is returned.  The node (agents/node.py) only
decodes, calls these and publishes.

Leader loss: a leader whose liveliness token is gone, or from whom nothing
fresh has been delivered for ``leader_timeout_s``, is lost.  Policy
``reattach_on_leader_loss`` (default): follow the lost leader's own leader
with the same relation; if the team leader is lost, its lowest-numbered
surviving follower leads the team to the target and the others follow that
one.  Otherwise (policy off) stop safely (v = 0, heading held).  When the lost
leader is heard again the follower returns to its assigned relation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import msgspec
import numpy as np
from msgspec.structs import replace

from agents.controller import Decision, LeaderState, Observation, decide, followers_by_leader
from agents.formations import relation_after_losses
from agents.params import Params
from agents.sensing import SensorModel, sensor_model
from protocol.faults import FaultRule, LinkStats, schedule_for
from protocol.geometry import wrap
from protocol.link import LeaderLink, fresh, silence
from protocol.messages import Cmd, Place, Relation, RunConfig, Sense, State, TeamCommand


@dataclass(frozen=True)
class AgentParams:
    """What one robot's agent knows of the run, fixed for the run."""

    robot: int
    radii: Mapping[int, float]
    sensors: SensorModel
    params: Params
    dt: float
    seed: int
    faults: tuple[FaultRule, ...]
    lockstep: bool = True
    radius: float = field(init=False)
    timeout_ticks: int = field(init=False)
    """leader_timeout_s in ticks (at least one)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", self.radii[self.robot])
        object.__setattr__(self, "timeout_ticks", max(1, round(self.params.leader_timeout_s / self.dt)))


def agent_params(config: RunConfig, robot: int, params: Params, lockstep: bool = True) -> AgentParams:
    """Robot ``robot``'s AgentParams for run ``config``; ValueError if it is not in the team."""
    radii = {r.id: r.radius for r in config.robots}
    if robot not in radii:
        raise ValueError(f"robot {robot} is not in run {config.run}'s team {sorted(radii)}")
    return AgentParams(
        robot, radii, sensor_model(config.sensors), params, config.dt, config.seed, tuple(config.faults), lockstep
    )


Speed = tuple[int, int, float, float]
"""A speed seen in a leader's State: (leader, tick, v) and the acceleration it gave."""


class AgentState(msgspec.Struct, frozen=True, kw_only=True):
    """What one agent carries from tick to tick.

    ``team`` is every robot's relation as commanded so far; ``gone`` the robots
    whose liveliness token vanished, ``silent`` the leaders unheard for the
    timeout; ``heard`` the tick each watched leader was last heard at;
    ``improvised`` leaders taken on by the loss policy whose link has brought
    nothing yet (not waited for: what they sent before it was opened never
    comes); ``links`` the leaders this robot listens to; ``followers`` the team's followers
    by leader with their radii (``followers_by_leader``), rebuilt whenever ``team`` changes.
    """

    team: Mapping[int, Relation]
    followers: Mapping[int, tuple[tuple[Relation, float], ...]]
    v: float = 0.0
    links: Mapping[int, LeaderLink[State]] = msgspec.field(default_factory=dict)
    link_stats: LinkStats = msgspec.field(default_factory=LinkStats)
    gone: frozenset[int] = frozenset()
    silent: frozenset[int] = frozenset()
    heard: Mapping[int, int] = msgspec.field(default_factory=dict)
    improvised: frozenset[int] = frozenset()
    pending: tuple[TeamCommand, ...] = ()
    seen_commands: frozenset[int] = frozenset()
    announced: Relation | None = None
    """The relation followed on the last tick (None before the first)."""
    assigned_then: Relation | None = None
    """The relation assigned on the last tick."""
    leader_losses: int = 0
    command_seq: int = 0
    """The seq of the last team command applied (0: the run's initial formation)."""
    place: Place | None = None
    """This robot's place in formation for its next State (C12; None: its pose)."""
    phibar: float | None = None
    """C18, the team leader: its heading low-passed while it moves (``travel_heading``)."""
    leader_speed: Speed | None = None
    """C19: the leader's last State used (robot, tick, v) and the acceleration it gave."""
    place_speed: Speed | None = None
    """C23: the same for the speed of the place relayed with it (robot, tick, v_place)."""


@dataclass(frozen=True)
class StepInputs:
    """One tick's inputs: the robot's sense, and the receiver's clock (ms, realtime links)."""

    sense: Sense
    now_ms: float = 0.0


@dataclass(frozen=True)
class StepDiag:
    """What one step decided and why, for diagnostics and /events."""

    decision: Decision
    relation: Relation
    v: float
    """The path velocity the tick started with (the decision's v_next is the next one)."""
    leader_age: int
    event: str | None = None
    """An /events line when the loss policy changed whom this robot follows."""


def initial_state(config: RunConfig, p: AgentParams) -> AgentState:
    """Before tick 0: the run's relations, at rest, listening to the assigned leader."""
    team = {r.robot: r for r in config.relations}
    state = AgentState(team=team, followers=followers_by_leader(team.values(), p.radii))
    return follow(state, relation(state, p).leader, p)


def relation(state: AgentState, p: AgentParams) -> Relation:
    """This robot's assigned relation."""
    return state.team[p.robot]


def effective_relation(state: AgentState, p: AgentParams) -> Relation:
    """The assigned relation, or what the leader-loss policy makes of it."""
    return relation_after_losses(
        relation(state, p), state.team, set(state.gone | state.silent), p.params.reattach_on_leader_loss
    )


# --- the links -------------------------------------------------------------------


def follow(state: AgentState, leader: int | None, p: AgentParams) -> AgentState:
    """Listen to ``leader``'s state (a no-op if already listening, or None)."""
    if leader is None or leader in state.links:
        return state
    schedule = schedule_for(p.faults, p.seed, leader, p.robot, p.dt, integer_delays=p.lockstep)
    link: LeaderLink[State] = LeaderLink(schedule, state.link_stats, p.lockstep)
    return replace(state, links={**state.links, leader: link})


def improvise(state: AgentState, leader: int | None, p: AgentParams) -> AgentState:
    """Listen to ``leader``, taken on by the loss policy: not waited for until first heard."""
    if leader is None or leader in state.links:
        return state
    return follow(replace(state, improvised=state.improvised | {leader}), leader, p)


def wanted_leaders(state: AgentState, p: AgentParams) -> set[int | None]:
    """The assigned leader, the one followed under the loss policy, and commanded ones to come."""
    wanted = {relation(state, p).leader, effective_relation(state, p).leader}
    return wanted | {r.leader for c in state.pending for r in c.relations or [] if r.robot == p.robot}


# --- folding messages into the state ---------------------------------------------


def receive_command(state: AgentState, command: TeamCommand, p: AgentParams) -> AgentState:
    """A team command, kept until its tick; a new leader it names is listened to at once."""
    if command.seq in state.seen_commands:
        return state
    state = replace(state, pending=(*state.pending, command), seen_commands=state.seen_commands | {command.seq})
    for r in command.relations or []:
        if r.robot == p.robot:
            state = follow(state, r.leader, p)
    return state


def apply_commands(state: AgentState, tick: int, p: AgentParams) -> AgentState:
    """The commands due by ``tick`` take effect, in order; links no longer needed are closed."""
    due = [c for c in state.pending if c.tick <= tick]
    if not due:
        return state
    team = dict(state.team)
    command_seq = state.command_seq
    for command in sorted(due, key=lambda c: c.seq):
        for r in command.relations or []:
            team[r.robot] = r
        command_seq = max(command_seq, command.seq)
    state = replace(
        state,
        team=team,
        followers=followers_by_leader(team.values(), p.radii),
        command_seq=command_seq,
        pending=tuple(c for c in state.pending if c.tick > tick),
    )
    state = follow(state, effective_relation(state, p).leader, p)
    wanted = wanted_leaders(state, p)
    return replace(state, links={j: link for j, link in state.links.items() if j in wanted})


def receive_link_faults(state: AgentState, p: AgentParams) -> AgentState:
    """The run's link faults changed live (``LinkCommand``, with ``p`` holding the new rules):
    every open leader link draws its fates from the new rules."""
    for leader, link in state.links.items():
        link.reschedule(schedule_for(p.faults, p.seed, leader, p.robot, p.dt, integer_delays=p.lockstep))
    return state


def receive_liveliness(state: AgentState, robot: int, alive: bool, p: AgentParams) -> tuple[AgentState, bool]:
    """A peer's liveliness token appeared or vanished: (state, whether it was this robot's leader)."""
    lost_leader = False
    if alive:
        state = replace(state, gone=state.gone - {robot})
    elif robot != p.robot and robot not in state.gone:
        lost_leader = robot == relation(state, p).leader
        state = replace(state, gone=state.gone | {robot}, leader_losses=state.leader_losses + int(lost_leader))
    return improvise(state, effective_relation(state, p).leader, p), lost_leader


# --- the step --------------------------------------------------------------------


def _leader_view(state: AgentState, leader: int, inputs: StepInputs) -> tuple[AgentState, bool, State | None]:
    """(state, ready to step, the freshest state of ``leader`` delivered by this tick).

    A leader taken on by the loss policy is not waited for until its link has
    brought a first message: what it sent before the link was opened never comes.
    """
    link = state.links[leader]
    ready, message = link.view(inputs.sense.tick, inputs.now_ms)
    if leader not in state.improvised or (ready and message is None):
        return state, ready, message
    if ready or link.arrivals:
        return replace(state, improvised=state.improvised - {leader}), ready, message
    return state, True, None


def _watch_silence(state: AgentState, leader: int, message: State | None, tick: int, p: AgentParams) -> AgentState:
    """Update how long ``leader`` has been unheard; count the moment it becomes silent."""
    heard, silent = silence(
        state.heard.get(leader),
        None if message is None else message.tick,
        tick,
        p.timeout_ticks,
        leader in state.silent,
    )
    newly = silent and leader not in state.silent
    return replace(
        state,
        heard={**state.heard, leader: heard},
        silent=state.silent | {leader} if silent else state.silent - {leader},
        improvised=state.improvised if message is None else state.improvised - {leader},
        leader_losses=state.leader_losses + int(newly),
    )


def leader_state(message: State, age_ticks: int, p: AgentParams, a_j: float = 0.0, a_place: float = 0.0) -> LeaderState:
    """What is known of the leader; with compensation, extrapolated over the message's age;
    ``a_j``: its acceleration (C19); ``a_place``: its relayed place's (C23)."""
    x, y, place = message.x, message.y, message.place
    if p.params.compensate_latency and age_ticks > 0:
        horizon = age_ticks * p.dt
        x += message.v * math.cos(message.phi) * horizon
        y += message.v * math.sin(message.phi) * horizon
        if place is not None:
            step = place.v * horizon
            place = replace(place, x=place.x + step * math.cos(place.phi), y=place.y + step * math.sin(place.phi))
    return LeaderState(x, y, message.phi, message.v, p.radii[message.robot], place, a_j, a_place)


def policy_event(state: AgentState, effective: Relation, p: AgentParams) -> tuple[AgentState, str | None]:
    """An /events line whenever the leader-loss policy changes whom this robot follows."""
    before, assigned_before, assigned = state.announced, state.assigned_then, relation(state, p)
    if before == effective and assigned_before == assigned:
        return state, None
    state = replace(state, announced=effective, assigned_then=assigned)
    diverted = effective != assigned
    was_diverted = before is not None and before != assigned_before
    if before is None or (not diverted and not was_diverted):
        return state, None
    if (before.leader, before.kind) == (effective.leader, effective.kind):
        return state, None
    robot = p.robot
    if not diverted:
        return state, f"robot {robot}: back to its leader {effective.leader}"
    if effective.leader is None:
        return state, f"robot {robot}: its leader is lost and the team leader too; it leads the team"
    if effective.kind is None:
        return state, f"robot {robot}: leader {assigned.leader} lost; stopped (policy: stop)"
    return state, (
        f"robot {robot}: leader {assigned.leader} lost; now follows robot {effective.leader} ({effective.kind})"
    )


#: C19: the most ticks between two of a leader's States that still give its acceleration.
ACCELERATION_TICKS = 10


def acceleration(last: Speed | None, robot: int, tick: int, v: float, dt: float) -> tuple[Speed, float]:
    """(v_k - v_k') / ((k - k') dt) from the speed v of ``robot``'s State k and the last one
    seen, k' < k (0 for the first, or across a gap of more than ACCELERATION_TICKS); with the
    record to keep.  The same State again (or an older one, reordered) gives the last one's."""
    if last is not None and last[0] == robot and tick <= last[1]:
        return last, last[3]
    a = 0.0
    if last is not None and last[0] == robot and tick - last[1] <= ACCELERATION_TICKS:
        a = (v - last[2]) / ((tick - last[1]) * dt)
    return (robot, tick, v, a), a


def leader_acceleration(state: AgentState, message: State, dt: float) -> tuple[AgentState, float]:
    """C19: a_j = (v_k - v_k') / ((k - k') dt) over the leader's last two States k' < k."""
    record, a_j = acceleration(state.leader_speed, message.robot, message.tick, message.v, dt)
    return (state if record is state.leader_speed else replace(state, leader_speed=record)), a_j


def place_acceleration(state: AgentState, message: State, dt: float) -> tuple[AgentState, float]:
    """C23: the acceleration of the formation, that of the place relayed with the leader's
    last two States (C12; the leader's own speed when it relays none: the team leader)."""
    v = message.v if message.place is None else message.place.v
    record, a_place = acceleration(state.place_speed, message.robot, message.tick, v, dt)
    return (state if record is state.place_speed else replace(state, place_speed=record)), a_place


def travel_heading(phibar: float | None, phi: float, v: float, dt: float, length: float) -> float:
    """C18: the team leader's heading low-passed over the path it travels, one ``length`` of
    path for its time constant: phibar_k = phibar_{k-1} + (1 - exp(-v dt / length))
    wrap(phi_k - phibar_{k-1}); held while it stands (v = 0)."""
    if phibar is None:
        return phi
    if v <= 0.0:
        return phibar
    return wrap(phibar + (1.0 - math.exp(-v * dt / length)) * wrap(phi - phibar))


def agent_step(
    state: AgentState,
    inputs: StepInputs,
    p: AgentParams,
    rng: np.random.Generator,
) -> tuple[AgentState, Cmd | None, StepDiag | None]:
    """One tick of the agent: (state, the command, why), or (state, None, None) to wait.

    Lockstep waits while the link has not brought what the fault model delivers
    by this tick, unless that leader is dead (liveliness); realtime never waits.
    The two standard normal draws of eqs. 14-15's noise come from ``rng``.
    """
    sense, tick = inputs.sense, inputs.sense.tick
    assigned = relation(state, p).leader
    if assigned is not None:
        # the assigned leader is watched even while the loss policy is in force
        state = follow(state, assigned, p)
        state, ready, message = _leader_view(state, assigned, inputs)
        # a silent leader is still waited for whenever the link schedule says its state is
        # delivered by this tick (deterministic); only a dead one (liveliness) is not
        if not ready and assigned not in state.gone:
            return state, None, None
        state = _watch_silence(state, assigned, fresh(message if ready else None, tick, p.timeout_ticks), tick, p)
    effective = effective_relation(state, p)
    leader: LeaderState | None = None
    age = 0
    if effective.leader is not None:
        if effective.leader != assigned:
            state = improvise(state, effective.leader, p)
        state, ready, message = _leader_view(state, effective.leader, inputs)
        if not ready:
            if effective.leader != assigned:
                return state, None, None
            message = None
        if message is not None:
            age, a_j, a_place = tick - message.tick, 0.0, 0.0
            if p.params.c19_leader_acceleration:
                state, a_j = leader_acceleration(state, message, p.dt)
            if p.params.c23_line_lead:
                state, a_place = place_acceleration(state, message, p.dt)
            leader = leader_state(message, age, p, a_j, a_place)
    state, event = policy_event(state, effective, p)
    if effective.leader is None and p.params.c18_travel_heading:
        phibar = travel_heading(state.phibar, sense.phi, state.v, p.params.dt, p.params.travel_length)
        state = replace(state, phibar=phibar)
    elif state.phibar is not None:  # a follower again: a later lead starts from its own heading
        state = replace(state, phibar=None)
    obs = Observation(sense.x, sense.y, sense.phi, state.v, p.radius, sense.ir_m, sense.target, leader, state.phibar)
    xi_heading, xi_velocity = rng.standard_normal(2)
    decision = decide(
        obs,
        effective,
        p.sensors,
        p.params,
        float(xi_heading),
        float(xi_velocity),
        state.followers,
    )
    diag = StepDiag(decision, effective, state.v, age, event)
    state = replace(state, v=decision.v_next, place=decision.place)
    return state, Cmd(tick=tick, robot=p.robot, v=decision.v_next, omega=decision.omega), diag
