"""The world node's rules: a silent agent's robot stops; a dead one stays as a body; a tick's
truth carries its senses and the commands received in it."""

from __future__ import annotations

import numpy as np

from deploy.runconfig import run_config, scenario_params
from deploy.scenario import parse_scenario
from protocol.bus import InProcessBus
from protocol.codec import decode, encode
from protocol.keys import Keys
from protocol.messages import Cmd, Sense, Truth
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


def _drive(
    bus: InProcessBus, keys: Keys, world: WorldNode, robots: list[int], v: float = 0.2, omega: float = 0.0
) -> None:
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
    bus.subscribe(keys.sense(1).replace("/1/", "/*/"), lambda key, payload: senses.append(decode(payload, Sense).robot))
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


def test_a_ticks_truth_carries_its_senses_and_commands_and_the_last_waits_for_finish() -> None:
    bus, keys, world = _world()
    truths: list[Truth] = []
    senses: dict[int, list[bytes]] = {0: [], 1: []}
    bus.subscribe(keys.truth(), lambda key, payload: truths.append(decode(payload, Truth)))
    for robot in (0, 1):
        bus.subscribe(keys.sense(robot), lambda key, payload, r=robot: senses[r].append(payload))
    world.begin_tick()
    bus.pump()
    assert truths == []  # tick 0's commands are not in yet
    bus.publish(keys.cmd(1), encode(Cmd(tick=0, robot=1, v=0.1, omega=0.0)))
    bus.publish(keys.cmd(7), encode(Cmd(tick=0, robot=7, v=0.1, omega=0.0)))  # not in the team
    bus.publish(keys.cmd(0), encode(Cmd(tick=0, robot=0, v=0.2, omega=0.5)))
    bus.pump()
    world.end_tick()
    world.begin_tick()
    bus.pump()
    assert [t.tick for t in truths] == [0]
    first = truths[0]
    assert [encode(s) for s in first.senses] == [senses[0][0], senses[1][0]]  # as sent
    assert [(c.tick, c.robot, c.v, c.omega) for c in first.cmds] == [(0, 0, 0.2, 0.5), (0, 1, 0.1, 0.0)]
    assert first.robots[0].x == 0.0  # the poses of tick 0, not of tick 1
    _drive(bus, keys, world, [0, 1])
    world.finish()
    bus.pump()
    assert [t.tick for t in truths] == [0, 1]
    assert [c.robot for c in truths[1].cmds] == [0, 1] and len(truths[1].senses) == 2
    world.finish()  # twice: nothing more
    bus.pump()
    assert len(truths) == 2


def test_a_command_on_another_robots_key_is_malformed_and_not_applied() -> None:
    """A robot may put on its own ``cmd`` key only (the access control): a command (and the
    state it carries) that names another robot there is counted and dropped, not relayed."""
    bus, keys, world = _world()
    truths: list[Truth] = []
    bus.subscribe(keys.truth(), lambda key, payload: truths.append(decode(payload, Truth)))
    world.begin_tick()
    bus.pump()
    bus.publish(keys.cmd(1), encode(Cmd(tick=0, robot=0, v=0.3, omega=1.0)))
    bus.pump()
    assert world.malformed.total == 1 and not world.ready()
    _drive(bus, keys, world, [0, 1])
    assert world.ready()
    world.end_tick()
    world.begin_tick()
    bus.pump()
    assert [(c.robot, c.omega) for c in truths[0].cmds] == [(0, 0.0), (1, 0.0)]
