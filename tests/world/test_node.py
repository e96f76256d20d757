"""The world node's rules: a silent agent's robot stops; a dead one stays as a body."""

from __future__ import annotations

import numpy as np

from deploy.runconfig import run_config, scenario_params
from deploy.scenario import parse_scenario
from protocol.bus import InProcessBus
from protocol.codec import decode, encode
from protocol.keys import Keys
from protocol.messages import Cmd, Sense
from world.node import WorldNode

TWO = """
[scenario]
duration_s = 10
[team]
count = 2
start = [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
[arena]
bounds = [-5.0, -5.0, 5.0, 5.0]
[target]
at = [4.0, 0.0]
[[phase]]
at_s = 0
formation = "column"
"""


def _world(realtime: bool = False) -> tuple[InProcessBus, Keys, WorldNode]:
    scenario = parse_scenario(TWO)
    bus, keys = InProcessBus(), Keys("t")
    config = run_config(scenario, "t", scenario_params(scenario))
    return bus, keys, WorldNode(bus, keys, config, realtime=realtime)


def _drive(bus: InProcessBus, keys: Keys, world: WorldNode, robots: list[int], v: float = 0.2,
           omega: float = 0.0) -> None:
    for robot in robots:
        bus.publish(keys.cmd(robot), encode(Cmd(tick=world.tick, robot=robot, v=v, omega=omega)))
    bus.pump()


def test_a_silent_agent_stops_in_lockstep() -> None:
    bus, keys, world = _world()
    for _ in range(20):
        world.begin_tick()
        bus.pump()
        _drive(bus, keys, world, [0, 1])
        world.end_tick()
    moving = world.poses.copy()
    assert world.v[1] > 0
    for _ in range(5):  # robot 1's agent goes silent
        world.begin_tick()
        bus.pump()
        _drive(bus, keys, world, [0])
        assert not world.ready()
        world.end_tick()
        assert world.v[1] == 0.0 and world.omega[1] == 0.0
    assert np.array_equal(world.poses[1], moving[1])  # it stopped where it was
    assert world.poses[0, 0] > moving[0, 0]  # the other one drove on
    assert world.missed == 5 and world.silent_ticks == 5


def test_realtime_holds_the_freshest_command_then_stops() -> None:
    bus, keys, world = _world(realtime=True)
    world.begin_tick()
    bus.pump()
    _drive(bus, keys, world, [0, 1], v=0.2)
    world.end_tick()
    held = []
    for _ in range(world.hold_ticks + 3):
        world.begin_tick()
        bus.pump()
        world.end_tick()
        held.append(world.v[1])
    assert held[: world.hold_ticks] == [0.2] * world.hold_ticks  # the last command, held
    assert held[-1] == 0.0  # then the robot stops


def test_a_dead_robot_gets_no_sense_and_stays_a_body() -> None:
    bus, keys, world = _world()
    senses: list[int] = []
    bus.subscribe(keys.sense(1).replace("/1/", "/*/"),
                  lambda key, payload: senses.append(decode(payload, Sense).robot))
    world.set_alive(1, False)
    world.poses[0] = (0.0, 0.55, np.pi / 2)  # robot 0 right below dead robot 1, facing it
    world.begin_tick()
    bus.pump()
    assert senses == [0]  # no sense for the dead one
    assert world.ready() is False
    _drive(bus, keys, world, [0])
    assert world.ready()
    for _ in range(40):  # drive robot 0 into robot 1's body: contact, never overlap
        world.end_tick()
        world.begin_tick()
        bus.pump()
        _drive(bus, keys, world, [0], v=0.3)
    gap = np.hypot(*(world.poses[0, :2] - world.poses[1, :2])) - 0.2
    assert gap > -1e-9
    assert any(c.other == "robot" for c in world.contacts) or gap < 1e-6
