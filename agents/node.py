"""The agent node: one robot's dynamics on the Bus.

Each tick: on its ``sense`` it publishes its ``state`` at once (pose and path
velocity), then, once its leader's link has delivered what the fault model
says it delivers by this tick (lockstep: without faults, the leader's state
of the same tick) or with the freshest state it has (realtime), it decides
and publishes ``cmd``.  It subscribes to its own sense, to the team commands
and to its current leader's state only.

Leader loss: a leader whose liveliness token is gone, or from whom nothing
has been delivered for ``leader_timeout_s``, is lost.  Policy
``reattach_on_leader_loss`` (default): follow the lost leader's own leader
with the same relation; if the team leader is lost, its lowest-numbered
surviving follower leads the team to the target and the others follow that
one.  Otherwise (policy off) stop safely (v = 0, heading held).  When the lost
leader is heard again the follower returns to its assigned relation.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass

import numpy as np

from agents.controller import LeaderState, Observation, SensorModel, decide
from agents.field import heading_field, phi_grid
from agents.formations import relation_after_losses
from agents.params import Params
from agents.sensing import ray_offsets
from protocol.bus import Bus, Subscription
from protocol.codec import CodecError, decode, encode
from protocol.faults import LinkInbox, LinkStats, schedule_for
from protocol.keys import Keys
from protocol.messages import (
    FIELD_SAMPLES,
    Cmd,
    Diag,
    Event,
    Relation,
    RunConfig,
    Sense,
    State,
    TeamCommand,
)

log = logging.getLogger(__name__)


@dataclass
class AgentStats:
    malformed: int = 0
    messages: int = 0
    leader_losses: int = 0


def sensor_model(config: RunConfig) -> SensorModel:
    spec = config.sensors
    return SensorModel(np.asarray(spec.zeta, dtype=float), spec.sector_width, spec.range_m,
                       ray_offsets(spec))


class AgentNode:
    """Robot ``robot_id``'s process logic, written against any Bus."""

    def __init__(
        self, bus: Bus, keys: Keys, robot_id: int, config: RunConfig, params: Params,
        lockstep: bool = True, diagnostics: bool = True,
    ) -> None:
        self.bus, self.keys, self.id, self.config = bus, keys, robot_id, config
        self.params, self.lockstep, self.diagnostics = params, lockstep, diagnostics
        self.radii = {r.id: r.radius for r in config.robots}
        if robot_id not in self.radii:
            raise ValueError(f"robot {robot_id} is not in run {config.run}'s team {sorted(self.radii)}")
        self.radius = self.radii[robot_id]
        self.sensors = sensor_model(config)
        self.rng = np.random.default_rng([config.seed, 1, robot_id])
        self.team: dict[int, Relation] = {r.robot: r for r in config.relations}
        self.relation = self.team[robot_id]
        self.v = 0.0
        self.stats = AgentStats()
        self.link = LinkStats()
        self.lost: set[int] = set()
        self.silent: set[int] = set()
        self._last_tick = config.ticks
        self._diag_every = max(1, round(params.diag_period_s / config.dt))
        self._lock: AbstractContextManager[object] = getattr(bus, "lock", None) or nullcontext()
        self._phi_grid = phi_grid(FIELD_SAMPLES)
        self._sense: Sense | None = None
        self._latest: dict[int, State] = {}
        self._heard: dict[int, int] = {}
        self._inboxes: dict[int, LinkInbox] = {}
        self._leader_subs: dict[int, Subscription] = {}
        self._pending: list[TeamCommand] = []
        self._seen_commands: set[int] = set()
        self._improvised: set[int] = set()
        self._effective: Relation | None = None
        self._assigned_then: Relation = self.relation
        """Leaders followed by the loss policy, until first heard."""
        self._subs = [
            bus.subscribe(keys.sense(robot_id), self.on_sense),
            bus.subscribe(keys.team_command(), self.on_command),
        ]
        self._follow(self.relation.leader)
        # publishers declared before the run starts, so that the first tick is not also the one
        # on which every agent's routes are built (64 agents at once missed the first 0.5 s)
        for key in (keys.state(robot_id), keys.cmd(robot_id), keys.event()):
            bus.advertise(key)
        if diagnostics:  # declares the diag publisher now, so its matching status is known early
            bus.has_subscribers(keys.diag(robot_id))

    # --- wiring -----------------------------------------------------------------

    def _follow(self, leader: int | None) -> None:
        if leader is None or leader in self._leader_subs:
            return
        schedule = schedule_for(tuple(self.config.faults), self.config.seed, leader, self.id,
                                self.config.dt, integer_delays=self.lockstep)
        self._inboxes[leader] = LinkInbox(schedule, self.link)
        self._leader_subs[leader] = self.bus.subscribe(self.keys.state(leader), self.on_leader_state)

    def _unfollow_unused(self) -> None:
        wanted = {self.relation.leader, self.effective_relation().leader}
        wanted |= {r.leader for c in self._pending for r in c.relations or [] if r.robot == self.id}
        for leader in [j for j in self._leader_subs if j not in wanted]:
            self._leader_subs.pop(leader).undeclare()
            self._inboxes.pop(leader, None)
            self._latest.pop(leader, None)

    def _apply_commands(self, tick: int) -> None:
        due = [c for c in self._pending if c.tick <= tick]
        if not due:
            return
        self._pending = [c for c in self._pending if c.tick > tick]
        for command in sorted(due, key=lambda c: c.seq):
            for r in command.relations or []:
                self.team[r.robot] = r
        self.relation = self.team[self.id]
        self._follow(self.effective_relation().leader)
        self._unfollow_unused()

    def effective_relation(self) -> Relation:
        """The assigned relation, or what the leader-loss policy makes of it."""
        return relation_after_losses(self.relation, self.team, self.lost | self.silent,
                                     self.params.reattach_on_leader_loss)

    # --- callbacks --------------------------------------------------------------

    def on_command(self, key: str, payload: bytes) -> None:
        self.stats.messages += 1
        try:
            command = decode(payload, TeamCommand)
        except CodecError as error:
            self._malformed(key, error)
            return
        if command.seq in self._seen_commands:
            return
        self._seen_commands.add(command.seq)
        self._pending.append(command)
        for r in command.relations or []:
            if r.robot == self.id:
                self._follow(r.leader)

    def on_liveliness(self, robot: int, alive: bool) -> None:
        """A peer's liveliness token appeared or vanished."""
        if alive:
            self.lost.discard(robot)
        elif robot != self.id and robot not in self.lost:
            self.lost.add(robot)
            if robot == self.relation.leader:
                self.stats.leader_losses += 1
                log.warning("robot %d: leader %d is gone", self.id, robot)
        leader = self.effective_relation().leader
        if leader is not None and leader not in self._leader_subs:
            self._improvised.add(leader)
        self._follow(leader)
        self._try_step()  # a sense may be waiting for the leader that just died

    def on_sense(self, key: str, payload: bytes) -> None:
        self.stats.messages += 1
        try:
            sense = decode(payload, Sense)
        except CodecError as error:
            self._malformed(key, error)
            return
        if sense.robot != self.id or len(sense.ir_m) != len(self.sensors.zeta):
            self._malformed(key, f"sense for robot {sense.robot} with {len(sense.ir_m)} readings")
            return
        self._apply_commands(sense.tick)
        self._sense = sense
        self.bus.publish(self.keys.state(self.id), encode(State(
            tick=sense.tick, t_s=sense.t_s, robot=self.id, x=sense.x, y=sense.y,
            phi=sense.phi, v=self.v)))
        self._try_step()

    def on_leader_state(self, key: str, payload: bytes) -> None:
        self.stats.messages += 1
        try:
            state = decode(payload, State)
        except CodecError as error:
            self._malformed(key, error)
            return
        inbox = self._inboxes.get(state.robot)
        if inbox is None:
            return
        if self.lockstep:
            inbox.arrive(state.tick, state)
            self._try_step()
            return
        inbox.stats.received += 1
        fate = inbox.schedule.fate(state.tick)
        inbox.stats.add_fate(fate)
        if not fate.delivered:
            return
        copies = 2 if fate.duplicated else 1
        if fate.delay > 0:
            timer = threading.Timer(fate.delay / 1000.0, self._deliver_late, (state, copies))
            timer.daemon = True
            timer.start()
        else:
            for _ in range(copies):
                self._deliver(state)

    def _deliver_late(self, state: State, copies: int) -> None:
        with self._lock:
            for _ in range(copies):
                self._deliver(state)

    def _deliver(self, state: State) -> None:
        previous = self._latest.get(state.robot)
        if previous is not None and previous.tick >= state.tick:
            self.link.stale += 1
            return
        self._latest[state.robot] = state
        self._try_step()

    def _malformed(self, key: str, error: object) -> None:
        self.stats.malformed += 1
        log.warning("robot %d: ignored a malformed message on %s: %s", self.id, key, error)

    # --- the step ---------------------------------------------------------------

    def _leader_view(self, leader: int, tick: int) -> tuple[bool, State | None]:
        """(ready to step, the freshest state of ``leader`` delivered by this tick)."""
        if not self.lockstep:
            return True, self._latest.get(leader)
        inbox = self._inboxes[leader]
        ready, state = inbox.view(tick)
        if not ready and leader in self._improvised:  # taken on by the loss policy just now:
            return True, None  # its state of this tick may have gone out before we subscribed
        if ready and state is not None:
            self._improvised.discard(leader)
        return ready, state if isinstance(state, State) else None

    def _check_silence(self, leader: int, state: State | None, tick: int) -> None:
        """A leader from whom nothing was delivered for leader_timeout_s is lost (silent)."""
        if state is not None:
            self._improvised.discard(leader)
            self._heard[leader] = state.tick
            if leader in self.silent and tick - state.tick < self._timeout_ticks():
                self.silent.discard(leader)
            return
        first = self._heard.setdefault(leader, tick)
        if tick - first >= self._timeout_ticks() and leader not in self.silent:
            self.silent.add(leader)
            self.stats.leader_losses += 1

    def _timeout_ticks(self) -> int:
        return max(1, round(self.params.leader_timeout_s / self.config.dt))

    def _try_step(self) -> None:
        sense = self._sense
        if sense is None:
            return
        tick = sense.tick
        assigned = self.relation.leader
        if assigned is not None:
            # the assigned leader is watched even while the loss policy is in force
            self._follow(assigned)
            ready, state = self._leader_view(assigned, tick)
            # a silent leader is still waited for whenever the link schedule says its state is
            # delivered by this tick (deterministic); only a dead one (liveliness) is not
            if not ready and assigned not in self.lost:
                return
            fresh = state if ready and state is not None and (
                tick - state.tick < self._timeout_ticks()) else None
            self._check_silence(assigned, fresh, tick)
        relation = self.effective_relation()
        leader: LeaderState | None = None
        age = 0
        if relation.leader is not None:
            if relation.leader != assigned and relation.leader not in self._leader_subs:
                self._improvised.add(relation.leader)
            self._follow(relation.leader)
            ready, state = self._leader_view(relation.leader, tick)
            if not ready:
                if relation.leader != assigned:
                    return
                state = None
            if state is not None:
                age = tick - state.tick
                leader = self._leader_state(state, age)
        self._step(sense, relation, leader, age)

    def _leader_state(self, state: State, age_ticks: int) -> LeaderState:
        """What is known of the leader; with compensation, extrapolated over the message's age."""
        x, y = state.x, state.y
        if self.params.compensate_latency and age_ticks > 0:
            horizon = age_ticks * self.config.dt
            x += state.v * math.cos(state.phi) * horizon
            y += state.v * math.sin(state.phi) * horizon
        return LeaderState(x, y, state.phi, state.v, self.radii[state.robot])

    def _announce_policy(self, sense: Sense, relation: Relation) -> None:
        """An /events line whenever the leader-loss policy changes whom this robot follows."""
        before = self._effective
        self._effective = relation
        diverted = relation != self.relation
        was_diverted = before is not None and before != self._assigned_then
        self._assigned_then = self.relation
        if before is None or (not diverted and not was_diverted):
            return
        if before is not None and (before.leader, before.kind) == (relation.leader, relation.kind):
            return
        if not diverted:
            text = f"robot {self.id}: back to its leader {relation.leader}"
        elif relation.leader is None:
            text = f"robot {self.id}: its leader is lost and the team leader too; it leads the team"
        elif relation.kind is None:
            text = f"robot {self.id}: leader {self.relation.leader} lost; stopped (policy: stop)"
        else:
            text = (f"robot {self.id}: leader {self.relation.leader} lost; now follows robot "
                    f"{relation.leader} ({relation.kind})")
        self.bus.publish(self.keys.event(), encode(Event(
            t_s=sense.t_s, text=text, level="warning", source=f"robot {self.id}")))

    def _step(self, sense: Sense, relation: Relation, leader: LeaderState | None, age: int) -> None:
        self._sense = None
        if relation.robot == self.id:
            self._announce_policy(sense, relation)
        started = time.perf_counter()
        obs = Observation(sense.x, sense.y, sense.phi, self.v, self.radius,
                          np.asarray(sense.ir_m, dtype=float), sense.target, leader)
        xi_heading, xi_velocity = self.rng.standard_normal(2)
        decision = decide(obs, relation, self.sensors, self.params,
                          float(xi_heading), float(xi_velocity),
                          [(r, self.radii[r.robot]) for r in self.team.values()])
        self.v = decision.v_next
        self.bus.publish(self.keys.cmd(self.id), encode(Cmd(
            tick=sense.tick, robot=self.id, v=decision.v_next, omega=decision.omega)))
        if self.diagnostics and self._diag_due(sense.tick) and self.bus.has_subscribers(
                self.keys.diag(self.id)):
            compute_us = (time.perf_counter() - started) * 1e6
            f_obstacles, f_formation = heading_field(decision, self._phi_grid)
            link = self.link
            self.bus.publish(self.keys.diag(self.id), encode(Diag(
                tick=sense.tick, t_s=sense.t_s, robot=self.id, regime=decision.regime,
                leader=relation.leader, phi=sense.phi, v=obs.v,
                f_obstacles=decision.f_obstacles, f_formation=decision.f_formation,
                phi_dot=decision.phi_dot, omega=decision.omega, v_d=decision.v_d,
                masked=decision.masked, compute_us=compute_us,
                received=link.received, stale=link.stale, malformed=self.stats.malformed,
                messages=self.stats.messages, dropped=link.dropped, delayed=link.delayed,
                duplicated=link.duplicated, reordered=link.reordered, leader_age=age,
                leader_losses=self.stats.leader_losses,
                field_obstacles=np.round(f_obstacles, 4).tolist(),
                field_formation=np.round(f_formation, 4).tolist(),
                field_total=np.round(f_obstacles + f_formation, 4).tolist())))

    def _diag_due(self, tick: int) -> bool:
        """Diagnostics every diag_period_s, and on the run's last tick (its counters are the totals)."""
        return tick % self._diag_every == 0 or tick >= self._last_tick

    def close(self) -> None:
        for sub in self._subs + list(self._leader_subs.values()):
            sub.undeclare()
        self._subs, self._leader_subs = [], {}
