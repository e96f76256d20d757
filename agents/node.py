"""The agent node: agents/step.py's pure agent wired to the Bus.

Each tick: on its ``sense`` it publishes its ``state`` at once (pose and path
velocity), then, once its leader's link has delivered what the fault model
says it delivers by this tick (lockstep: without faults, the leader's state
of the same tick) or with the freshest state it has (realtime), it decides
and publishes ``cmd``.  It subscribes to its own sense, to the team commands
(``team/*``: formation and target, link faults) and to the leaders its state
listens to (protocol/link.py), nothing else.
The node decodes, counts, calls ``agent_step`` and publishes; the decisions,
the link model and the leader-loss policy are in agents/step.py.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import TypeVar

import msgspec
import numpy as np

from agents.field import heading_field, phi_grid
from agents.params import Params
from agents.step import (
    AgentState,
    StepDiag,
    StepInputs,
    agent_params,
    agent_step,
    apply_commands,
    initial_state,
    receive_command,
    receive_link_faults,
    receive_liveliness,
)
from protocol.bus import Bus, Subscription
from protocol.codec import CodecError, decode, encode
from protocol.faults import LinkStats
from protocol.keys import Keys
from protocol.malformed import MalformedLog
from protocol.messages import FIELD_SAMPLES, Diag, Event, LinkCommand, Message, RunConfig, Sense, State, TeamCommand

log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)


def _now_ms() -> float:
    return time.monotonic() * 1e3


class AgentNode:
    """Robot ``robot_id``'s process logic, written against any Bus."""

    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        robot_id: int,
        config: RunConfig,
        params: Params,
        lockstep: bool = True,
        diagnostics: bool = True,
    ) -> None:
        self.bus, self.keys, self.id = bus, keys, robot_id
        self.p = agent_params(config, robot_id, params, lockstep)
        self.state: AgentState = initial_state(config, self.p)
        self.rng = np.random.default_rng([config.seed, 1, robot_id])
        self.diagnostics = diagnostics
        self.messages = 0
        self.malformed = MalformedLog(f"robot {robot_id}", self._report)
        self._t_s = 0.0  # of the latest sense
        self._last_tick = config.ticks
        self._diag_every = max(1, round(params.diag_period_s / config.dt))
        self._phi_grid = phi_grid(FIELD_SAMPLES)
        self._sense: Sense | None = None
        self._told: State | None = None  # the state published for the latest sense
        self._state_key, self._cmd_key = keys.state(robot_id), keys.cmd(robot_id)
        self._leader_subs: dict[int, Subscription] = {}
        self._synced: object = None  # the state's links the subscriptions were last matched to
        self._subs = [
            bus.subscribe(keys.sense(robot_id), self.on_sense),
            bus.subscribe(keys.team(), self.on_team),
        ]
        self._link_seq = 0  # the latest LinkCommand applied
        self._sync_links()
        # publishers declared before the run starts, so that the first tick is not also the one
        # on which every agent's routes are built (64 agents at once missed the first 0.5 s)
        for key in (keys.state(robot_id), keys.cmd(robot_id), keys.robot_event(robot_id)):
            bus.advertise(key)
        if diagnostics:  # declares the diag publisher now, so its matching status is known early
            bus.has_subscribers(keys.diag(robot_id))

    @property
    def link(self) -> LinkStats:
        """What the fault model did to this robot's incoming leader states."""
        return self.state.link_stats

    def counters(self) -> dict[str, int]:
        """The link counters, malformed messages, messages and leader losses, for the summary."""
        return {
            **vars(self.link),
            "malformed": self.malformed.total,
            "messages": self.messages,
            "leader_losses": self.state.leader_losses,
        }

    # --- wiring -----------------------------------------------------------------

    def _report(self, text: str) -> None:
        self.bus.publish(
            self.keys.robot_event(self.id),
            encode(Event(t_s=self._t_s, text=text, level="warning", source=f"robot {self.id}")),
        )

    def _sync_links(self) -> None:
        """Subscribe to the leaders the state listens to, and only those."""
        links = self.state.links
        if links is self._synced:
            return
        self._synced = links
        for leader in [j for j in self._leader_subs if j not in links]:
            self._leader_subs.pop(leader).undeclare()
        for leader in [j for j in links if j not in self._leader_subs]:
            self._leader_subs[leader] = self.bus.subscribe(self.keys.state(leader), self.on_leader_state)

    # --- callbacks --------------------------------------------------------------

    def _received(self, key: str, payload: bytes, kind: type[M]) -> M | None:
        """Count one message and decode it; a malformed one is noted and gives None."""
        self.messages += 1
        try:
            return decode(payload, kind)
        except CodecError as error:
            self.malformed.note(key, error)
            return None

    def on_team(self, key: str, payload: bytes) -> None:
        """``team/command`` or ``team/link``: one subscription for both."""
        if key == self.keys.team_link():
            self.on_link(key, payload)
        else:
            self.on_command(key, payload)

    def on_command(self, key: str, payload: bytes) -> None:
        command = self._received(key, payload, TeamCommand)
        if command is None:
            return
        if command.joins:  # robots that join live: their radii, before their relations take effect
            radii = {**self.p.radii, **{spec.id: spec.radius for spec in command.joins}}
            self.p = dataclasses.replace(self.p, radii=radii)
        self.state = receive_command(self.state, command, self.p)
        self._sync_links()

    def on_link(self, key: str, payload: bytes) -> None:
        """The run's link faults changed live: the latest command's rules, from its tick on."""
        command = self._received(key, payload, LinkCommand)
        if command is None:
            return
        if command.seq <= self._link_seq:
            return
        self._link_seq = command.seq
        self.p = dataclasses.replace(self.p, faults=tuple(command.faults))
        self.state = receive_link_faults(self.state, self.p)

    def adopt_link_seq(self, other: AgentNode) -> None:
        """A robot that joined live holds ``other``'s link faults: the same LinkCommand seq."""
        self._link_seq = other._link_seq

    def on_liveliness(self, robot: int, alive: bool) -> None:
        """A peer's liveliness token appeared or vanished."""
        self.state, lost_leader = receive_liveliness(self.state, robot, alive, self.p)
        if lost_leader:
            log.warning("robot %d: leader %d is gone", self.id, robot)
        self._sync_links()
        self._try_step()  # a sense may be waiting for the leader that just died

    def on_sense(self, key: str, payload: bytes) -> None:
        sense = self._received(key, payload, Sense)
        if sense is None:
            return
        if sense.robot != self.id or len(sense.ir_m) != len(self.p.sensors.zeta):
            self.malformed.note(key, f"sense for robot {sense.robot} with {len(sense.ir_m)} readings")
            return
        self._t_s = sense.t_s
        self.state = apply_commands(self.state, sense.tick, self.p)
        self._sync_links()
        self._sense = sense
        self._told = State(
            tick=sense.tick,
            t_s=sense.t_s,
            robot=self.id,
            x=sense.x,
            y=sense.y,
            phi=sense.phi,
            v=self.state.v,
            place=self.state.place,
        )
        self.bus.publish(self._state_key, encode(self._told))
        self._try_step()

    def on_leader_state(self, key: str, payload: bytes) -> None:
        message = self._received(key, payload, State)
        if message is None:
            return
        link = self.state.links.get(message.robot)
        if link is None:
            return
        link.arrive(message, _now_ms())
        self._try_step()

    # --- the step ---------------------------------------------------------------

    def _try_step(self) -> None:
        sense = self._sense
        if sense is None:
            return
        started = time.perf_counter()
        self.state, cmd, diag = agent_step(self.state, StepInputs(sense, _now_ms()), self.p, self.rng)
        self._sync_links()
        if cmd is None or diag is None:
            return  # waiting for the leader's link
        self._sense = None
        if diag.event is not None:
            self.bus.publish(
                self.keys.robot_event(self.id),
                encode(Event(t_s=sense.t_s, text=diag.event, level="warning", source=f"robot {self.id}")),
            )
        # the tick's state rides with the command: the world relays both to the recorder
        self.bus.publish(self._cmd_key, encode(msgspec.structs.replace(cmd, state=self._told)))
        if self.diagnostics and self._diag_due(sense.tick) and self.bus.has_subscribers(self.keys.diag(self.id)):
            compute_us = (time.perf_counter() - started) * 1e6
            self.bus.publish(self.keys.diag(self.id), encode(self._diag(sense, diag, compute_us)))

    def _diag(self, sense: Sense, diag: StepDiag, compute_us: float) -> Diag:
        decision, link = diag.decision, self.link
        f_obstacles, f_formation = heading_field(decision, self._phi_grid)
        # the three samplings rounded and listed in one numpy call each, not three
        field_obstacles, field_formation, field_total = np.round(
            np.stack((f_obstacles, f_formation, f_obstacles + f_formation)), 4
        ).tolist()
        return Diag(
            tick=sense.tick,
            t_s=sense.t_s,
            robot=self.id,
            regime=decision.regime,
            leader=diag.relation.leader,
            phi=sense.phi,
            v=diag.v,
            f_obstacles=decision.f_obstacles,
            f_formation=decision.f_formation,
            phi_dot=decision.phi_dot,
            omega=decision.omega,
            v_d=decision.v_d,
            masked=decision.masked,
            compute_us=compute_us,
            received=link.received,
            stale=link.stale,
            malformed=self.malformed.total,
            messages=self.messages,
            dropped=link.dropped,
            delayed=link.delayed,
            duplicated=link.duplicated,
            reordered=link.reordered,
            leader_age=diag.leader_age,
            leader_losses=self.state.leader_losses,
            command=self.state.command_seq,
            field_obstacles=field_obstacles,
            field_formation=field_formation,
            field_total=field_total,
        )

    def _diag_due(self, tick: int) -> bool:
        """Diagnostics every diag_period_s, and on the run's last tick (its counters are the totals)."""
        return tick % self._diag_every == 0 or tick >= self._last_tick

    def close(self) -> None:
        self.malformed.flush()
        for sub in self._subs + list(self._leader_subs.values()):
            sub.undeclare()
        self._subs, self._leader_subs = [], {}
