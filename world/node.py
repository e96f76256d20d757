"""The world node: the lockstep clock, the bodies and the IR sensors on the Bus.

``begin_tick`` publishes every live robot's ``sense``, the tick, and the
previous tick's ``truth``; the world then waits for every live robot's ``cmd``
of that tick (``ready``); ``end_tick`` integrates to the next tick; ``finish``
publishes the last tick's truth.  A tick's truth goes out one tick late
because it carries the commands received during the tick (for the recorder).

The rule for a silent agent: in lockstep, a robot whose agent sent no command
for a tick stops (v = 0, omega = 0) for that tick.  In realtime, the robot
keeps the freshest command it has for up to ``hold_ticks`` ticks, then stops.
A robot whose process died (its liveliness token is gone) stops where it is; its
body stays in the arena (others sense it and collide with it); it is no longer waited for.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import msgspec
import numpy as np

from protocol.bus import Bus
from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys
from protocol.malformed import MalformedLog
from protocol.messages import (
    Cmd,
    Contact,
    Event,
    RobotTruth,
    RunConfig,
    Sense,
    TeamCommand,
    Truth,
    WorldMap,
    WorldTick,
)
from world.arena import Arena, make_arena
from world.physics import Contact as PhysicsContact
from world.physics import resolve_collisions, step_unicycle
from world.sensors import SensorLayout, read_ir

log = logging.getLogger(__name__)


def arena_of(world_map: WorldMap) -> Arena:
    return make_arena(world_map.bounds, world_map.circles, world_map.polygons)


def contact_message(contact: PhysicsContact) -> Contact:
    """A physics contact as a wire Contact (walls have index 0)."""
    return Contact(a=contact.a, other=contact.kind, index=max(contact.index, 0), x=float(contact.x), y=float(contact.y))


class WorldNode:
    """Bodies, sensors and the clock of one run."""

    def __init__(
        self,
        bus: Bus,
        keys: Keys,
        config: RunConfig,
        realtime: bool = False,
        hold_ticks: int = 10,
    ) -> None:
        self.bus, self.keys, self.config = bus, keys, config
        self.arena = arena_of(config.world)
        spec = config.sensors
        self.layout = SensorLayout(
            np.asarray(spec.zeta, dtype=float), spec.sector_width, spec.rays_per_sensor, spec.range_m, spec.noise_std_m
        )
        self.ids = [r.id for r in config.robots]
        self.index = {rid: i for i, rid in enumerate(self.ids)}
        self.radii = np.array([r.radius for r in config.robots], dtype=float)
        self.poses = np.array([[r.x, r.y, r.phi] for r in config.robots], dtype=float)
        self.v = np.zeros(len(self.ids))
        self.omega = np.zeros(len(self.ids))
        self.alive = np.ones(len(self.ids), dtype=bool)
        self.target: tuple[float, float] = config.target
        self.rng = np.random.default_rng([config.seed, 2]) if spec.noise_std_m > 0 else None
        self.tick = 0
        self.dt = config.dt
        self.contacts: list[Contact] = []
        self.malformed = MalformedLog("world", self._report)
        self.silent_ticks = 0
        self._cmds: dict[int, Cmd] = {}
        self._received: list[Cmd] = []  # since the last truth, for the recorder
        self._truth: Truth | None = None  # this tick's, published with the next tick's senses
        self.realtime, self.hold_ticks = realtime, hold_ticks
        self.missed = 0
        self.after_cmd: Callable[[], None] | None = None
        self._pending: list[TeamCommand] = []
        self._dead_on_arrival: set[int] = set()  # robots gone before their body joined
        self._subs = [
            bus.subscribe(keys.cmd_all(), self.on_cmd),
            bus.subscribe(keys.team_command(), self.on_command),
        ]
        self._sense_keys = {rid: keys.sense(rid) for rid in self.ids}  # the keys of every tick, spelled once
        self._cmd_keys = {rid: keys.cmd(rid) for rid in self.ids}
        self._tick_key, self._truth_key = keys.tick(), keys.truth()
        for key in [keys.world_map(), keys.tick(), keys.truth(), *map(keys.sense, self.ids)]:
            bus.advertise(key)  # routes in place before tick 0 (see AgentNode)

    @property
    def t_s(self) -> float:
        return self.tick * self.dt

    def on_cmd(self, key: str, payload: bytes) -> None:
        try:
            cmd = decode(payload, Cmd)
        except CodecError as error:
            self.malformed.note(key, error)
            return
        if cmd.robot not in self.index:
            return
        if key != self._cmd_keys[cmd.robot]:  # the access control lets a robot put on its own key only
            self.malformed.note(key, f"a command for robot {cmd.robot}")
            return
        self._received.append(cmd)
        if cmd.tick == self.tick or (
            self.realtime
            and cmd.tick < self.tick
            and (cmd.robot not in self._cmds or self._cmds[cmd.robot].tick < cmd.tick)
        ):
            self._cmds[cmd.robot] = cmd
            if self.after_cmd is not None:
                self.after_cmd()

    def _report(self, text: str) -> None:
        self.bus.publish(
            self.keys.world_event(), encode(Event(t_s=self.t_s, text=text, level="warning", source="world"))
        )

    def on_command(self, key: str, payload: bytes) -> None:
        try:
            self._pending.append(decode(payload, TeamCommand))
        except CodecError as error:
            self.malformed.note(key, error)

    def _apply_commands(self) -> None:
        for command in [c for c in self._pending if c.tick <= self.tick]:
            if command.target is not None:
                self.target = command.target
            for spec in command.joins or []:
                if spec.id not in self.index:
                    self.add_body(spec.id, spec.radius, spec.x, spec.y, spec.phi)
        self._pending = [c for c in self._pending if c.tick > self.tick]

    def begin_tick(self) -> None:
        """Publish this tick: every live robot's sense and the clock; then the previous truth."""
        self._apply_commands()
        if self.realtime:
            self._cmds = {r: c for r, c in self._cmds.items() if self.tick - c.tick <= self.hold_ticks}
        else:
            self._cmds.clear()
        t_s = self.t_s
        if self.tick == 0:
            self.bus.publish(self.keys.world_map(), encode(self.config.world))
        ir = read_ir(self.poses, self.radii, self.layout, self.arena, self.rng)
        # the senses first: they start the tick's critical path; the clock and the truth
        # go to observers only
        senses = []
        poses, alive = self.poses.tolist(), self.alive.tolist()  # Python floats and bools, listed at once
        for i, rid in enumerate(self.ids):
            if alive[i]:
                x, y, phi = poses[i]
                sense = Sense(
                    tick=self.tick, t_s=t_s, robot=rid, x=x, y=y, phi=phi, ir_m=ir[i].tolist(), target=self.target
                )
                self.bus.publish(self._sense_keys[rid], encode(sense))
                senses.append(sense)
        self.bus.publish(self._tick_key, encode(WorldTick(tick=self.tick, t_s=t_s)))
        self._publish_truth()
        self._truth = Truth(
            tick=self.tick,
            t_s=t_s,
            robots=[
                RobotTruth(id=rid, x=p[0], y=p[1], phi=p[2], v=v, alive=a)
                for rid, p, v, a in zip(self.ids, poses, self.v.tolist(), alive, strict=True)
            ],
            contacts=self.contacts,
            malformed=self.malformed.total,
            senses=senses,
        )

    def _publish_truth(self) -> None:
        """The pending tick's truth, with the commands of that tick (or older) received so far."""
        truth = self._truth
        if truth is None:
            return
        cmds = sorted((c for c in self._received if c.tick <= truth.tick), key=lambda c: (c.tick, c.robot))
        self._received = [c for c in self._received if c.tick > truth.tick]
        self.bus.publish(self._truth_key, encode(msgspec.structs.replace(truth, cmds=cmds)))
        self._truth = None

    def finish(self) -> None:
        """Publish the last tick's truth: call it once the last tick's commands are in."""
        self._publish_truth()

    def ready(self) -> bool:
        """Every live robot has sent its cmd for this tick."""
        return all(
            rid in self._cmds and self._cmds[rid].tick == self.tick for i, rid in enumerate(self.ids) if self.alive[i]
        )

    def end_tick(self) -> None:
        """Integrate to the next tick with the commands received (silent robots stop)."""
        cfg = self.config
        for i, rid in enumerate(self.ids):
            cmd = self._cmds.get(rid)
            if self.alive[i] and (cmd is None or cmd.tick != self.tick):
                self.missed += 1
            if cmd is None or not self.alive[i]:
                self.v[i] = self.omega[i] = 0.0
                self.silent_ticks += int(self.alive[i])
            else:
                self.v[i] = min(max(cmd.v, cfg.v_min), cfg.v_max)
                self.omega[i] = min(max(cmd.omega, -cfg.omega_max), cfg.omega_max)
        moved = step_unicycle(self.poses, self.v, self.omega, self.dt)
        self.poses, contacts = resolve_collisions(moved, self.radii, self.arena)
        self.contacts = [contact_message(c) for c in contacts]
        self.tick += 1

    def add_body(self, robot: int, radius: float, x: float, y: float, phi: float) -> None:
        """A robot joins the run (a live ``add_robot``: in-process directly, distributed by a
        TeamCommand's ``joins``): its body at rest, sensed and integrated from the next tick
        this world begins."""
        self.ids.append(robot)
        self.index[robot] = len(self.ids) - 1
        self._sense_keys[robot], self._cmd_keys[robot] = self.keys.sense(robot), self.keys.cmd(robot)
        self.radii = np.append(self.radii, radius)
        self.poses = np.vstack([self.poses, [x, y, phi]])
        self.v, self.omega = np.append(self.v, 0.0), np.append(self.omega, 0.0)
        self.alive = np.append(self.alive, robot not in self._dead_on_arrival)

    def set_alive(self, robot: int, alive: bool) -> None:
        """A robot's process is up (or gone); for a robot whose body has not joined yet, how it
        joins."""
        if robot in self.index:
            self.alive[self.index[robot]] = alive
        elif alive:
            self._dead_on_arrival.discard(robot)
        else:
            self._dead_on_arrival.add(robot)

    def close(self) -> None:
        self.malformed.flush()
        for sub in self._subs:
            sub.undeclare()
        self._subs = []
