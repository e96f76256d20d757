"""The agent node: one robot's dynamics on the Bus.

Each tick: on its ``sense`` it publishes its ``state`` at once (pose and path
velocity), then, once it has its leader's state of the same tick (lockstep)
or with the freshest one it has (realtime), it decides and publishes ``cmd``.
It subscribes to its own sense, to the team commands and to its current
leader's state only.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from agents.controller import LeaderState, Observation, SensorModel, decide
from agents.field import heading_field, phi_grid
from agents.params import Params
from agents.sensing import ray_offsets
from protocol.bus import Bus, Subscription
from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys
from protocol.messages import (
    FIELD_SAMPLES,
    Cmd,
    Diag,
    Relation,
    RunConfig,
    Sense,
    State,
    TeamCommand,
)

log = logging.getLogger(__name__)


@dataclass
class LinkStats:
    received: int = 0
    stale: int = 0
    malformed: int = 0
    messages: int = 0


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
        self.bus, self.keys, self.id = bus, keys, robot_id
        self.params, self.lockstep, self.diagnostics = params, lockstep, diagnostics
        self.radii = {r.id: r.radius for r in config.robots}
        if robot_id not in self.radii:
            raise ValueError(f"robot {robot_id} is not in run {config.run}'s team {sorted(self.radii)}")
        self.radius = self.radii[robot_id]
        self.sensors = sensor_model(config)
        self.rng = np.random.default_rng([config.seed, 1, robot_id])
        self.relation = next(r for r in config.relations if r.robot == robot_id)
        self.v = 0.0
        self.stats = LinkStats()
        self._phi_grid = phi_grid(FIELD_SAMPLES)
        self._sense: Sense | None = None
        self._leader_states: dict[int, State] = {}
        self._leader_subs: dict[int, Subscription] = {}
        self._pending: list[TeamCommand] = []
        self._subs = [
            bus.subscribe(keys.sense(robot_id), self.on_sense),
            bus.subscribe(keys.team_command(), self.on_command),
        ]
        self._follow(self.relation.leader)

    # --- wiring -----------------------------------------------------------------

    def _follow(self, leader: int | None) -> None:
        if leader is not None and leader not in self._leader_subs:
            self._leader_subs[leader] = self.bus.subscribe(self.keys.state(leader), self.on_leader_state)

    def _apply_commands(self, tick: int) -> None:
        due = [c for c in self._pending if c.tick <= tick]
        if not due:
            return
        self._pending = [c for c in self._pending if c.tick > tick]
        for command in due:
            mine = [r for r in command.relations or [] if r.robot == self.id]
            if mine:
                self.relation = mine[0]
        for leader in list(self._leader_subs):
            if leader != self.relation.leader and not any(
                r.robot == self.id and r.leader == leader
                for c in self._pending for r in c.relations or []
            ):
                self._leader_subs.pop(leader).undeclare()
                self._leader_states.pop(leader, None)
        self._follow(self.relation.leader)

    # --- callbacks --------------------------------------------------------------

    def on_command(self, key: str, payload: bytes) -> None:
        self.stats.messages += 1
        try:
            command = decode(payload, TeamCommand)
        except CodecError as error:
            self._malformed(key, error)
            return
        self._pending.append(command)
        for r in command.relations or []:
            if r.robot == self.id:
                self._follow(r.leader)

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
        if state.robot not in self._leader_subs:
            return
        self.stats.received += 1
        previous = self._leader_states.get(state.robot)
        if previous is not None and previous.tick >= state.tick:
            self.stats.stale += 1
            return
        self._leader_states[state.robot] = state
        self._try_step()

    def _malformed(self, key: str, error: object) -> None:
        self.stats.malformed += 1
        log.warning("robot %d: ignored a malformed message on %s: %s", self.id, key, error)

    # --- the step ---------------------------------------------------------------

    def _leader_view(self, relation: Relation, tick: int) -> tuple[bool, LeaderState | None]:
        """(ready to step, what is known of the leader)."""
        if relation.leader is None:
            return True, None
        state = self._leader_states.get(relation.leader)
        if self.lockstep and (state is None or state.tick < tick):
            return False, None
        if state is None:
            return True, None
        return True, LeaderState(state.x, state.y, state.phi, state.v, self.radii[relation.leader])

    def _try_step(self) -> None:
        sense = self._sense
        if sense is None:
            return
        ready, leader = self._leader_view(self.relation, sense.tick)
        if not ready:
            return
        self._sense = None
        started = time.perf_counter()
        obs = Observation(sense.x, sense.y, sense.phi, self.v, self.radius,
                          np.asarray(sense.ir_m, dtype=float), sense.target, leader)
        xi_heading, xi_velocity = self.rng.standard_normal(2)
        decision = decide(obs, self.relation, self.sensors, self.params,
                          float(xi_heading), float(xi_velocity))
        self.v = decision.v_next
        self.bus.publish(self.keys.cmd(self.id), encode(Cmd(
            tick=sense.tick, robot=self.id, v=decision.v_next, omega=decision.omega)))
        if self.diagnostics:
            compute_us = (time.perf_counter() - started) * 1e6
            f_obstacles, f_formation = heading_field(decision, self._phi_grid)
            self.bus.publish(self.keys.diag(self.id), encode(Diag(
                tick=sense.tick, t_s=sense.t_s, robot=self.id, regime=decision.regime,
                leader=self.relation.leader, phi=sense.phi, v=obs.v,
                f_obstacles=decision.f_obstacles, f_formation=decision.f_formation,
                phi_dot=decision.phi_dot, omega=decision.omega, v_d=decision.v_d,
                masked=decision.masked, compute_us=compute_us,
                received=self.stats.received, stale=self.stats.stale,
                malformed=self.stats.malformed, messages=self.stats.messages,
                field_obstacles=np.round(f_obstacles, 4).tolist(),
                field_formation=np.round(f_formation, 4).tolist(),
                field_total=np.round(f_obstacles + f_formation, 4).tolist())))

    def close(self) -> None:
        for sub in self._subs + list(self._leader_subs.values()):
            sub.undeclare()
        self._subs, self._leader_subs = [], {}
