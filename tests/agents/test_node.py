"""The agent node on the in-process Bus, driven by scripted messages: no world, no other agent.

Robot 2 of a 4-robot column (0 <- 1 <- 2 <- 3) is the node under test; the test
plays the world (its senses) and its leaders (their states), tick by tick.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from agents.node import AgentNode
from agents.params import Params
from deploy.runconfig import run_config
from deploy.scenario import load_scenario
from protocol.bus import InProcessBus
from protocol.codec import decode_any, encode
from protocol.faults import FaultRule
from protocol.keys import Keys
from protocol.messages import Cmd, Diag, Event, Relation, RunConfig, Sense, State, TeamCommand

CASES = Path(__file__).parent.parent / "cases"
ME = 2
QUIET = {"q_heading": 0.0, "q_velocity": 0.0}  # no noise: a stop is exactly v = 0


def _config(params: Params, faults: tuple[FaultRule, ...] = ()) -> RunConfig:
    config = run_config(load_scenario(str(CASES / "column-4.toml")), "t", params)
    return msgspec.structs.replace(config, faults=list(faults))


class Script:
    """The world and the leaders around robot ``ME``, played by the test."""

    def __init__(self, faults: tuple[FaultRule, ...] = (), lockstep: bool = True, **overrides: float | bool) -> None:
        self.params = Params(dt=0.05).with_overrides({**QUIET, **overrides})
        self.config = _config(self.params, faults)
        self.bus = InProcessBus()
        self.keys = Keys("t")
        self.seen: list[tuple[str, object]] = []
        self.bus.subscribe(self.keys.everything(), lambda key, payload: self.seen.append((key, _decode(payload))))
        self.node = AgentNode(self.bus, self.keys, ME, self.config, self.params, lockstep=lockstep)
        self.zeta = len(self.config.sensors.zeta)
        self.range_m = self.config.sensors.range_m

    def sense(self, tick: int, x: float = -1.4) -> None:
        self.bus.publish(
            self.keys.sense(ME),
            encode(
                Sense(
                    tick=tick,
                    t_s=tick * 0.05,
                    robot=ME,
                    x=x,
                    y=0.0,
                    phi=0.0,
                    ir_m=[self.range_m] * self.zeta,
                    target=(18.0, 0.0),
                )
            ),
        )
        self.bus.pump()

    def state(self, robot: int, tick: int, x: float | None = None, v: float = 0.3) -> None:
        x = -0.7 * robot if x is None else x
        self.bus.publish(
            self.keys.state(robot), encode(State(tick=tick, t_s=tick * 0.05, robot=robot, x=x, y=0.0, phi=0.0, v=v))
        )
        self.bus.pump()

    def tick(self, tick: int, *leaders: int) -> Cmd | None:
        """Robot ME's sense of ``tick`` and its ``leaders``' states of the same tick; its cmd."""
        self.sense(tick)
        for robot in leaders:
            self.state(robot, tick)
        return self.cmd(tick)

    def cmd(self, tick: int) -> Cmd | None:
        cmds = [m for _, m in self.seen if isinstance(m, Cmd) and m.tick == tick]
        assert len(cmds) <= 1, f"{len(cmds)} commands for tick {tick}"
        return cmds[0] if cmds else None

    def diag(self, tick: int) -> Diag:
        return next(m for _, m in self.seen if isinstance(m, Diag) and m.tick == tick)

    def events(self) -> list[str]:
        return [m.text for _, m in self.seen if isinstance(m, Event)]

    def subscribed_leaders(self) -> set[int]:
        return set(self.node._leader_subs)


def _decode(payload: bytes) -> object:
    try:
        return decode_any(payload)
    except Exception:  # junk published by a test
        return payload


# --- lockstep: waits for exactly what the link delivers ------------------------------


def test_the_state_goes_out_on_the_sense_and_the_cmd_waits_for_the_leader() -> None:
    s = Script()
    s.sense(0)
    states = [m for _, m in s.seen if isinstance(m, State) and m.robot == ME]
    assert [(m.tick, m.v) for m in states] == [(0, 0.0)]
    assert s.cmd(0) is None, "stepped without its leader's state of the tick"
    s.state(1, 0)
    cmd = s.cmd(0)
    assert cmd is not None and cmd.robot == ME
    assert s.diag(0).leader == 1 and s.diag(0).leader_age == 0
    assert s.subscribed_leaders() == {1}


def test_a_state_of_another_robot_or_tick_does_not_release_the_step() -> None:
    s = Script()
    s.sense(1)
    s.state(0, 1)  # not its leader: not even subscribed
    s.state(1, 0)  # its leader, an older tick: the link delivers tick 1 by tick 1
    assert s.cmd(1) is None
    s.state(1, 1)
    assert s.cmd(1) is not None


def test_latency_in_ticks_uses_the_state_sent_that_many_ticks_before_whatever_the_order() -> None:
    s = Script(faults=(FaultRule(latency=2),))
    for tick in range(2):
        assert s.tick(tick) is not None  # nothing is due by ticks 0 and 1: no leader known yet
        assert s.diag(tick).leader_age == 0
    s.sense(2)
    assert s.cmd(2) is None, "the state of tick 0 is due by tick 2: it is waited for"
    s.state(1, 2)
    s.state(1, 1)
    assert s.cmd(2) is None, "states sent after tick 0 are not due yet"
    s.state(1, 0)
    assert s.cmd(2) is not None and s.diag(2).leader_age == 2
    s.sense(3)
    assert s.cmd(3) is not None and s.diag(3).leader_age == 2, "tick 1's state arrived already"
    assert s.node.counters()["delayed"] == 4  # ticks 0-3 of the link, each delayed


def test_a_link_that_drops_everything_makes_the_leader_silent_after_the_timeout() -> None:
    timeout = 10  # leader_timeout_s = 0.5 s at dt = 0.05
    s = Script(faults=(FaultRule(sender="1", receiver=str(ME), drop=1.0),), leader_timeout_s=0.5)
    for tick in range(timeout):
        assert s.tick(tick, 1) is not None  # a dropped message is never waited for
        assert s.diag(tick).leader == 1
    assert s.node.counters()["leader_losses"] == 0
    assert s.subscribed_leaders() == {1}
    # silent now: it follows its leader's own leader, with the same relation, at once
    assert s.tick(timeout) is not None, "a leader taken on just now is not waited for"
    assert s.diag(timeout).leader == 0 and s.subscribed_leaders() == {0, 1}
    assert s.node.counters()["leader_losses"] == 1
    assert s.events() == [f"robot {ME}: leader 1 lost; now follows robot 0 (column)"]
    s.state(0, timeout)  # the link to 0 has brought a message: from now on 0 is waited for
    s.sense(timeout + 1)
    assert s.cmd(timeout + 1) is None
    s.state(0, timeout + 1, x=-0.5, v=0.3)
    assert s.cmd(timeout + 1) is not None and s.diag(timeout + 1).leader_age == 0
    assert s.diag(timeout + 1).f_formation != 0.0 or s.diag(timeout + 1).v_d > 0.0
    assert s.node.counters()["dropped"] == timeout + 2
    assert s.node.counters()["leader_losses"] == 1, "a loss is counted once"


def test_a_silent_leader_heard_again_is_followed_again() -> None:
    cut = FaultRule(sender="1", receiver=str(ME), drop=1.0, until_s=0.5)  # ticks 0-9 dropped
    s = Script(faults=(cut,), leader_timeout_s=0.25)  # 5 ticks
    for tick in range(12):
        s.sense(tick)
        s.state(0, tick)
        s.state(1, tick)
        assert s.cmd(tick) is not None
    assert [s.diag(t).leader for t in (0, 4, 5, 9, 10, 11)] == [1, 1, 0, 0, 1, 1]
    assert s.events() == [
        f"robot {ME}: leader 1 lost; now follows robot 0 (column)",
        f"robot {ME}: back to its leader 1",
    ]
    assert s.node.counters()["leader_losses"] == 1


def test_policy_off_stops_the_follower_of_a_silent_leader() -> None:
    cut = FaultRule(sender="1", receiver=str(ME), drop=1.0, from_s=1.0)  # from tick 20
    s = Script(faults=(cut,), leader_timeout_s=0.25, reattach_on_leader_loss=False)
    for tick in range(60):
        assert s.tick(tick, 0, 1) is not None
    assert s.diag(19).v_d > 0.1 and s.cmd(19) is not None and s.cmd(19).v > 0.1, "it was moving"
    assert all(s.diag(t).leader == 1 for t in range(60)), "it does not re-attach"
    assert all(s.diag(t).v_d == 0.0 for t in range(25, 60)), "told to stop: v_d = 0"
    speeds = [c.v for t in range(25, 60) if (c := s.cmd(t)) is not None]
    assert speeds == sorted(speeds, reverse=True) and speeds[-1] < 0.01
    assert s.events() == [f"robot {ME}: leader 1 lost; stopped (policy: stop)"]


# --- liveliness -------------------------------------------------------------------------


def test_a_dead_leader_is_not_waited_for_and_its_leader_is_followed() -> None:
    s = Script()
    assert s.tick(0, 1) is not None
    s.sense(1)
    assert s.cmd(1) is None
    s.node.on_liveliness(1, alive=False)  # its token vanished while the tick waits for it
    assert s.cmd(1) is None, "waits for the leader it re-attached to, which is alive"
    s.state(0, 1)
    assert s.cmd(1) is not None and s.diag(1).leader == 0
    assert s.node.counters()["leader_losses"] == 1
    s.node.on_liveliness(1, alive=True)
    assert s.tick(2, 1) is not None and s.diag(2).leader == 1
    assert s.events()[-1] == f"robot {ME}: back to its leader 1"


def test_when_the_whole_chain_is_dead_the_lowest_surviving_follower_leads_the_team() -> None:
    s = Script()
    assert s.tick(0, 1) is not None
    for robot in (0, 1):
        s.node.on_liveliness(robot, alive=False)
    s.sense(1)
    assert s.cmd(1) is not None, "nobody is left to wait for"
    assert s.diag(1).leader is None and s.diag(1).regime == "leader"
    assert s.events() == [f"robot {ME}: its leader is lost and the team leader too; it leads the team"]


def test_a_leader_taken_on_by_the_policy_is_waited_for_once_its_link_brought_a_message() -> None:
    s = Script()
    assert s.tick(0, 1) is not None
    s.node.on_liveliness(1, alive=False)  # no tick waiting: robot 0 is taken on, not yet heard
    assert s.subscribed_leaders() == {0, 1}
    s.sense(1)
    assert s.cmd(1) is not None, "what 0 sent before the link was opened never comes"
    assert s.diag(1).leader == 0 and s.diag(1).f_formation == 0.0  # nothing known of it: holds
    s.state(0, 1)
    s.sense(2)
    assert s.cmd(2) is None, "heard once: its state of tick 2 is waited for, as any leader's"
    s.state(0, 2, x=0.5)
    assert s.cmd(2) is not None and s.diag(2).leader == 0 and s.diag(2).leader_age == 0
    assert s.diag(2).f_formation != 0.0 or s.diag(2).v_d > 0.0, "it follows robot 0"


# --- team commands ------------------------------------------------------------------------


def test_a_team_command_subscribes_on_receipt_switches_at_its_tick_and_closes_the_old_link() -> None:
    s = Script()
    command = TeamCommand(seq=1, tick=3, t_s=0.15, relations=[Relation(robot=ME, leader=0, kind="line", d=0.5, side=1)])
    s.bus.publish(s.keys.team_command(), encode(command))
    s.bus.pump()
    assert s.subscribed_leaders() == {0, 1}, "the future leader is listened to at once"
    for tick in range(3):
        assert s.tick(tick, 1) is not None and s.diag(tick).leader == 1
    s.bus.publish(s.keys.team_command(), encode(command))  # a repeat is ignored
    assert s.tick(3, 0) is not None and s.diag(3).leader == 0
    assert s.subscribed_leaders() == {0}
    assert s.events() == [], "a commanded switch is not a loss"


# --- realtime: the same link model, on the receiver's clock ---------------------------------


def test_realtime_never_waits_and_uses_the_freshest_state() -> None:
    s = Script(lockstep=False)
    s.sense(0)
    assert s.cmd(0) is not None and s.diag(0).leader_age == 0  # nothing known yet
    s.state(1, 3)
    s.state(1, 2)  # older: stale
    s.sense(5)
    assert s.cmd(5) is not None and s.diag(5).leader_age == 2
    assert s.node.counters()["stale"] == 1


# --- malformed input ------------------------------------------------------------------------


def test_malformed_input_is_counted_and_the_tick_goes_on() -> None:
    s = Script()
    s.bus.publish(s.keys.sense(ME), b"\x00junk")
    s.bus.publish(s.keys.state(1), b"\xc1")
    s.bus.publish(s.keys.team_command(), encode(State(tick=0, t_s=0, robot=1, x=0, y=0, phi=0, v=0)))
    s.bus.pump()
    assert s.node.malformed.counts == {s.keys.sense(ME): 1, s.keys.state(1): 1, s.keys.team_command(): 1}
    assert len(s.events()) == 1, "one report at once, the rest in the next summary"
    assert s.tick(0, 1) is not None
    assert s.diag(0).malformed == 3


@pytest.mark.parametrize("ir", [[], [0.1]])
def test_a_sense_with_the_wrong_number_of_readings_is_refused(ir: list[float]) -> None:
    s = Script()
    s.bus.publish(s.keys.sense(ME), encode(Sense(tick=0, t_s=0.0, robot=ME, x=0, y=0, phi=0, ir_m=ir)))
    s.bus.pump()
    assert s.node.malformed.total == 1
    s.state(1, 0)
    assert s.cmd(0) is None
