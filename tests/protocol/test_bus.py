"""InProcessBus (protocol/bus.py): FIFO delivery on pump, Zenoh key matching, undeclare, re-entrancy."""

from __future__ import annotations

import pytest
import zenoh

from protocol.bus import Callback, InProcessBus, Subscription
from protocol.keys import Keys

Log = list[tuple[str, str, bytes]]


def _recorder(log: Log, name: str) -> Callback:
    def callback(key: str, payload: bytes) -> None:
        log.append((name, key, payload))

    return callback


def test_nothing_is_delivered_before_pump() -> None:
    bus = InProcessBus()
    log: Log = []
    bus.subscribe("a/b", _recorder(log, "s"))
    bus.publish("a/b", b"1")
    bus.publish("a/b", b"2")
    assert log == []
    assert bus.pending == 2
    assert bus.pump() == 2
    assert log == [("s", "a/b", b"1"), ("s", "a/b", b"2")]
    assert bus.pending == 0
    assert bus.pump() == 0  # nothing left
    assert bus.delivered == 2


def test_fifo_across_keys_and_subscribers_in_subscription_order() -> None:
    bus = InProcessBus()
    log: Log = []
    bus.subscribe("x/**", _recorder(log, "all"))
    bus.subscribe("x/a", _recorder(log, "a"))
    bus.subscribe("x/b", _recorder(log, "b"))
    for key, payload in (("x/b", b"1"), ("x/a", b"2"), ("x/b", b"3"), ("x/a", b"4")):
        bus.publish(key, payload)
    assert bus.pump() == 8
    assert log == [
        ("all", "x/b", b"1"),
        ("b", "x/b", b"1"),
        ("all", "x/a", b"2"),
        ("a", "x/a", b"2"),
        ("all", "x/b", b"3"),
        ("b", "x/b", b"3"),
        ("all", "x/a", b"4"),
        ("a", "x/a", b"4"),
    ]


def test_unmatched_key_is_dropped() -> None:
    bus = InProcessBus()
    log: Log = []
    bus.subscribe("a/b", _recorder(log, "s"))
    bus.publish("a/c", b"1")
    assert bus.pump() == 0
    assert log == [] and bus.pending == 0


@pytest.mark.parametrize(
    ("expr", "key", "matches"),
    [
        ("a/*", "a/b", True),
        ("a/*", "a/b/c", False),  # * is exactly one chunk
        ("a/*", "a", False),
        ("*/b", "x/b", True),
        ("a/*/c", "a/x/c", True),
        ("a/*/c", "a/x/y/c", False),
        ("a/**", "a", True),  # ** is zero or more chunks
        ("a/**", "a/b", True),
        ("a/**", "a/b/c/d", True),
        ("a/**", "b/a", False),
        ("**/c", "c", True),
        ("**/c", "a/b/c", True),
        ("**/c", "a/b/c/d", False),
        ("a/**/d", "a/d", True),
        ("a/**/d", "a/b/c/d", True),
        ("a/**/d", "a/b/c", False),
        ("a/b", "a/b", True),
        ("a/b", "a/bb", False),
        ("a/$*b", "a/xxb", True),  # $* inside a chunk
        ("a/$*b", "a/xxc", False),
    ],
)
def test_wildcards_follow_zenoh_rules(expr: str, key: str, matches: bool) -> None:
    bus = InProcessBus()
    log: Log = []
    bus.subscribe(expr, _recorder(log, "s"))
    bus.publish(key, b"p")
    bus.pump()
    assert (log == [("s", key, b"p")]) is matches


def test_run_keys_and_recorder_subscription() -> None:
    keys = Keys("run1")
    bus = InProcessBus()
    everything: Log = []
    cmds: Log = []
    bus.subscribe(keys.everything(), _recorder(everything, "rec"))
    bus.subscribe(keys.cmd_all(), _recorder(cmds, "world"))
    bus.publish(keys.cmd(3), b"c3")
    bus.publish(keys.state(3), b"s3")
    bus.publish(keys.cmd(12), b"c12")
    bus.publish("formations/other/robot/3/cmd", b"other run")
    bus.pump()
    assert [p for _, _, p in everything] == [b"c3", b"s3", b"c12"]
    assert [(k, p) for _, k, p in cmds] == [
        ("formations/run1/robot/3/cmd", b"c3"),
        ("formations/run1/robot/12/cmd", b"c12"),
    ]


def test_the_recorder_hears_every_key_but_the_senses_commands_and_states() -> None:
    """Those come inside the world's truth, the states inside the commands (one message a
    tick instead of 3N)."""
    keys = Keys("run1")
    bus = InProcessBus()
    heard: Log = []
    for expr in keys.recorded():
        bus.subscribe(expr, _recorder(heard, "rec"))
    wire = [
        keys.sense(3),
        keys.cmd(3),
        keys.state(3),
        keys.diag(3),
        keys.tick(),
        keys.truth(),
        keys.world_map(),
        keys.team_command(),
        keys.run_config(),
        keys.control(),
        keys.event(),
        keys.robot_event(3),
    ]
    for key in wire:
        bus.publish(key, key.encode())
    bus.pump()
    assert [k for _, k, _ in heard] == wire[3:]
    assert keys.topic(keys.sense(3)) == "/robot/3/sense"


@pytest.mark.parametrize("bad", ["a//b", "/a", "a/", "a/b*"])
def test_invalid_expression_rejected_on_subscribe(bad: str) -> None:
    with pytest.raises(zenoh.ZError):
        InProcessBus().subscribe(bad, lambda key, payload: None)


def test_undeclare_stops_delivery_even_of_queued_messages() -> None:
    bus = InProcessBus()
    log: Log = []
    keep = bus.subscribe("k", _recorder(log, "keep"))
    drop = bus.subscribe("k", _recorder(log, "drop"))
    bus.publish("k", b"1")
    bus.pump()
    bus.publish("k", b"2")  # queued before undeclare
    drop.undeclare()
    drop.undeclare()  # idempotent
    bus.publish("k", b"3")
    bus.pump()
    assert log == [("keep", "k", b"1"), ("drop", "k", b"1"), ("keep", "k", b"2"), ("keep", "k", b"3")]
    keep.undeclare()
    bus.publish("k", b"4")
    assert bus.pump() == 0


def test_undeclare_from_inside_a_callback() -> None:
    bus = InProcessBus()
    log: Log = []
    subs: dict[str, Subscription] = {}

    def first(key: str, payload: bytes) -> None:
        log.append(("first", key, payload))
        subs["second"].undeclare()

    bus.subscribe("k", first)
    subs["second"] = bus.subscribe("k", _recorder(log, "second"))
    bus.publish("k", b"1")
    assert bus.pump() == 1
    assert log == [("first", "k", b"1")]


def test_messages_published_in_a_callback_are_delivered_in_the_same_pump() -> None:
    bus = InProcessBus()
    log: Log = []

    def relay(key: str, payload: bytes) -> None:
        log.append(("relay", key, payload))
        bus.publish("out", payload + b"!")

    bus.subscribe("in", relay)
    bus.subscribe("out", _recorder(log, "sink"))
    bus.publish("in", b"a")
    bus.publish("in", b"b")
    assert bus.pump() == 4
    # FIFO: the relayed messages queue behind what was already published
    assert log == [("relay", "in", b"a"), ("relay", "in", b"b"), ("sink", "out", b"a!"), ("sink", "out", b"b!")]
    assert bus.pending == 0


def test_chain_of_callbacks_settles_in_one_pump() -> None:
    bus = InProcessBus()
    seen: list[int] = []

    def step(key: str, payload: bytes) -> None:
        n = int(payload)
        seen.append(n)
        if n < 5:
            bus.publish("loop", str(n + 1).encode())

    bus.subscribe("loop", step)
    bus.publish("loop", b"0")
    assert bus.pump() == 6
    assert seen == [0, 1, 2, 3, 4, 5]


def test_subscribe_inside_callback_sees_later_messages() -> None:
    bus = InProcessBus()
    log: Log = []

    def late_join(key: str, payload: bytes) -> None:
        if payload == b"1":
            bus.subscribe("k", _recorder(log, "late"))

    bus.subscribe("k", late_join)
    bus.publish("k", b"1")
    bus.publish("k", b"2")
    bus.pump()
    assert log == [("late", "k", b"2")]


def test_close_drops_queue_and_subscriptions() -> None:
    bus = InProcessBus()
    log: Log = []
    bus.subscribe("k", _recorder(log, "s"))
    bus.publish("k", b"1")
    bus.close()
    assert bus.pending == 0
    bus.publish("k", b"2")
    assert bus.pump() == 0
    assert log == []
