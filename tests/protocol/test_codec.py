"""The wire codec (protocol/codec.py): round trips, and nothing but CodecError on bad input."""

from __future__ import annotations

import copy
import math
from typing import Any

import msgspec
import msgspec.inspect as mi
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.codec import CodecError, decode, decode_any, encode, to_builtins
from protocol.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Cmd,
    Message,
    RunConfig,
    State,
    WorldMap,
    WorldTick,
)

SETTINGS = settings(
    max_examples=200,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
FEW = settings(SETTINGS, max_examples=60)

# --- strategies and examples, built from each Struct's declared schema -------------
#
# Built from msgspec.inspect.type_info with st.builds per Struct, so every field of
# every message type is covered (and a field added to protocol/messages.py is
# covered without editing this file).  Floats are finite and within the declared
# bounds; an unknown kind of field type fails loudly.

I64 = (-(2**63), 2**63 - 1)


def _float_bounds(t: mi.FloatType) -> tuple[float, float, bool, bool]:
    low = t.ge if t.ge is not None else t.gt
    high = t.le if t.le is not None else t.lt
    return (
        -1e300 if low is None else float(low),
        1e300 if high is None else float(high),
        t.gt is not None,
        t.lt is not None,
    )


def strategy_for(t: mi.Type) -> st.SearchStrategy[Any]:
    if isinstance(t, mi.FloatType):
        low, high, ex_low, ex_high = _float_bounds(t)
        return st.floats(
            min_value=low,
            max_value=high,
            exclude_min=ex_low,
            exclude_max=ex_high,
            allow_nan=False,
            allow_infinity=False,
        )
    if isinstance(t, mi.IntType):
        low = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else I64[0])
        high = t.le if t.le is not None else (t.lt - 1 if t.lt is not None else I64[1])
        return st.integers(min_value=max(low, I64[0]), max_value=min(high, I64[1]))
    if isinstance(t, mi.BoolType):
        return st.booleans()
    if isinstance(t, mi.StrType):
        return st.text(max_size=12)
    if isinstance(t, mi.NoneType):
        return st.none()
    if isinstance(t, mi.LiteralType):
        return st.sampled_from(t.values)
    if isinstance(t, mi.UnionType):
        return st.one_of(*(strategy_for(u) for u in t.types))
    if isinstance(t, mi.ListType):
        return st.lists(strategy_for(t.item_type), max_size=4)
    if isinstance(t, mi.TupleType):
        return st.tuples(*(strategy_for(u) for u in t.item_types))
    if isinstance(t, mi.DictType):
        return st.dictionaries(strategy_for(t.key_type), strategy_for(t.value_type), max_size=4)
    if isinstance(t, mi.StructType):
        fields = {f.name: strategy_for(f.type) for f in t.fields if f.name != "schema"}
        return st.builds(t.cls, **fields)
    if isinstance(t, mi.DataclassType):  # FaultRule: valid values only (its __post_init__ checks)
        probability = st.floats(min_value=0.0, max_value=1.0)
        return st.builds(
            t.cls, drop=probability, duplicate=probability, latency=st.floats(min_value=0.0, max_value=100.0)
        )
    raise TypeError(f"no strategy for field type {t!r}: extend tests/protocol/test_codec.py")


def sample_for(t: mi.Type) -> Any:
    """A deterministic valid value with every optional part present (a float in every float slot)."""
    if isinstance(t, mi.FloatType):
        low, high, ex_low, ex_high = _float_bounds(t)
        return next(
            v
            for v in (0.5, 1.5, -0.5, 0.0)
            if (low < v or (low == v and not ex_low)) and (v < high or (v == high and not ex_high))
        )
    if isinstance(t, mi.IntType):
        low = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else 1)
        return max(low, 1) if t.le is None or max(low, 1) <= t.le else low
    if isinstance(t, mi.BoolType):
        return True
    if isinstance(t, mi.StrType):
        return "s"
    if isinstance(t, mi.LiteralType):
        return t.values[0]
    if isinstance(t, mi.UnionType):
        return sample_for(next(u for u in t.types if not isinstance(u, mi.NoneType)))
    if isinstance(t, mi.ListType):
        return [sample_for(t.item_type)]
    if isinstance(t, mi.TupleType):
        return tuple(sample_for(u) for u in t.item_types)
    if isinstance(t, mi.DictType):
        return {sample_for(t.key_type): sample_for(t.value_type)}
    if isinstance(t, mi.StructType):
        return t.cls(**{f.name: sample_for(f.type) for f in t.fields if f.name != "schema"})
    if isinstance(t, mi.DataclassType):
        return t.cls(**{f.name: sample_for(f.type) for f in t.fields if f.name not in ("from_s", "until_s")})
    raise TypeError(f"no sample for field type {t!r}: extend tests/protocol/test_codec.py")


STRATEGIES: dict[type[Message], st.SearchStrategy[Any]] = {
    kind: strategy_for(mi.type_info(kind)) for kind in MESSAGE_TYPES
}
EXAMPLES: list[Message] = [sample_for(mi.type_info(kind)) for kind in MESSAGE_TYPES]
EXAMPLE_IDS = [type(m).__name__ for m in EXAMPLES]


def _expect_codec_error_only(payload: bytes, kind: type[Message] | None) -> None:
    """decode either succeeds with the right type or raises CodecError; anything else fails the test."""
    try:
        result = decode_any(payload) if kind is None else decode(payload, kind)
    except CodecError:
        return
    assert isinstance(result, kind if kind is not None else MESSAGE_TYPES)


def _builtins(message: Message) -> Any:
    """to_builtins with every tuple made a list, so that leaves can be replaced in place."""

    def listify(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: listify(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [listify(v) for v in x]
        return x

    return listify(to_builtins(message))


def _float_paths(data: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a float leaf of a builtins structure."""
    if isinstance(data, float):
        return [path]
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _float_paths(v, (*path, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in _float_paths(v, (*path, i))]
    return []


def _replaced(data: Any, path: tuple[Any, ...], value: Any) -> Any:
    out = copy.deepcopy(data)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


# --- round trips ------------------------------------------------------------------


def test_every_message_type_has_a_strategy_and_an_example() -> None:
    assert set(STRATEGIES) == set(MESSAGE_TYPES)
    assert {type(m) for m in EXAMPLES} == set(MESSAGE_TYPES)
    assert len(MESSAGE_TYPES) >= 9


def test_hand_written_messages_round_trip() -> None:
    cmd = Cmd(tick=3, robot=1, v=0.2, omega=-0.4)
    assert decode(encode(cmd), Cmd) == cmd
    state = State(tick=3, t_s=0.15, robot=1, x=1.5, y=-2.0, phi=0.3, v=0.2)
    assert decode_any(encode(state)) == state
    tick = WorldTick(tick=0, t_s=0.0)
    assert msgspec.msgpack.decode(encode(tick)) == {"type": "tick", "schema": SCHEMA_VERSION, "tick": 0, "t_s": 0.0}


def test_sample_examples_populate_optional_parts() -> None:
    run_config = next(m for m in EXAMPLES if isinstance(m, RunConfig))
    assert run_config.relations and run_config.robots and run_config.world.circles and run_config.params
    assert all(isinstance(m, Message) for m in EXAMPLES)


@pytest.mark.parametrize("kind", MESSAGE_TYPES, ids=lambda k: k.__name__)
@SETTINGS
@given(data=st.data())
def test_round_trip(kind: type[Message], data: st.DataObject) -> None:
    message = data.draw(STRATEGIES[kind])
    payload = encode(message)
    back = decode(payload, kind)
    assert type(back) is kind
    assert back == message
    again = decode_any(payload)
    assert type(again) is kind and again == message
    assert encode(back) == payload


@pytest.mark.parametrize("message", EXAMPLES, ids=EXAMPLE_IDS)
def test_example_round_trip_and_builtins(message: Message) -> None:
    assert decode(encode(message), type(message)) == message
    builtins = to_builtins(message)
    assert builtins["schema"] == SCHEMA_VERSION
    assert isinstance(builtins["type"], str)


@pytest.mark.parametrize("message", EXAMPLES, ids=EXAMPLE_IDS)
def test_wrong_type_is_codec_error(message: Message) -> None:
    payload = encode(message)
    for other in MESSAGE_TYPES:
        if other is not type(message):
            with pytest.raises(CodecError):
                decode(payload, other)


# --- malformed input: CodecError and nothing else --------------------------------

json_like = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats()
    | st.text(max_size=10)
    | st.binary(max_size=10),
    lambda children: (
        st.lists(children, max_size=5)
        | st.dictionaries(st.text(max_size=10) | st.integers(-3, 3), children, max_size=5)
    ),
    max_leaves=25,
)
TAGS = [to_builtins(m)["type"] for m in EXAMPLES] + ["bogus", ""]
FIELD_NAMES = sorted({f.name for kind in MESSAGE_TYPES for f in msgspec.structs.fields(kind)})
message_shaped = st.builds(
    lambda tag, schema, fields: {"type": tag, **schema, **fields},
    st.sampled_from(TAGS) | json_like,
    st.fixed_dictionaries({}, optional={"schema": st.integers(-2, 3) | json_like}),
    st.dictionaries(st.sampled_from(FIELD_NAMES), json_like, max_size=6),
)

KINDS_AND_ANY: list[type[Message] | None] = [*MESSAGE_TYPES, None]
KIND_IDS = [k.__name__ if k is not None else "decode_any" for k in KINDS_AND_ANY]


@SETTINGS
@given(payload=st.binary(max_size=256))
def test_random_bytes_only_codec_error(payload: bytes) -> None:
    for kind in KINDS_AND_ANY:  # every message type, and decode_any
        _expect_codec_error_only(payload, kind)


@SETTINGS
@given(value=json_like | message_shaped)
def test_random_msgpack_only_codec_error(value: Any) -> None:
    payload = msgspec.msgpack.encode(value)
    for kind in KINDS_AND_ANY:  # every message type, and decode_any
        _expect_codec_error_only(payload, kind)


@pytest.mark.parametrize("kind", MESSAGE_TYPES, ids=lambda k: k.__name__)
@FEW
@given(data=st.data())
def test_mutated_valid_message_only_codec_error(kind: type[Message], data: st.DataObject) -> None:
    builtins = to_builtins(data.draw(STRATEGIES[kind]))
    key = data.draw(st.sampled_from(sorted(builtins)))
    builtins[key] = data.draw(json_like)
    payload = msgspec.msgpack.encode(builtins)
    _expect_codec_error_only(payload, kind)
    _expect_codec_error_only(payload, None)


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",
        b"\xdd\xff\xff\xff\xff",
        b"\xdf\xff\xff\xff\xff",
        b"\xc6\xff\xff\xff\xff",
        b"\x91" * 10_000 + b"\xc0",
        msgspec.msgpack.encode({"type": "bogus", "schema": 1}),
    ],
    ids=["empty", "reserved", "huge-array", "huge-map", "huge-bin", "deep", "unknown-tag"],
)
@pytest.mark.parametrize("kind", KINDS_AND_ANY, ids=KIND_IDS)
def test_crafted_payloads_are_codec_errors(payload: bytes, kind: type[Message] | None) -> None:
    with pytest.raises(CodecError):
        decode_any(payload) if kind is None else decode(payload, kind)


@pytest.mark.parametrize("message", EXAMPLES, ids=EXAMPLE_IDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_float_is_codec_error(message: Message, bad: float) -> None:
    builtins = _builtins(message)
    paths = _float_paths(_builtins(message))
    if not paths:
        pytest.skip(f"{type(message).__name__} has no float field")
    for path in paths:
        payload = msgspec.msgpack.encode(_replaced(builtins, path, bad))
        with pytest.raises(CodecError):
            decode(payload, type(message))
        with pytest.raises(CodecError):
            decode_any(payload)


def test_float_path_walker_self_check() -> None:
    paths = _float_paths({"a": 1.0, "b": [2, 3.0, {"c": 4.5}], "d": True, "e": "x"})
    assert _builtins(WorldMap(bounds=(0.0, 1.0, 2.0, 3.0)))["bounds"] == [0.0, 1.0, 2.0, 3.0]
    assert paths == [("a",), ("b", 1), ("b", 2, "c")]
    # RunConfig's nested floats are found (sensors.zeta, world.circles, ...)
    run_config = next(m for m in EXAMPLES if isinstance(m, RunConfig))
    assert ("sensors", "zeta", 0) in _float_paths(_builtins(run_config))
    assert ("world", "circles", 0, 2) in _float_paths(_builtins(run_config))


def test_non_finite_param_override_is_codec_error() -> None:
    run_config = next(m for m in EXAMPLES if isinstance(m, RunConfig))
    assert run_config.params == {"s": 0.5}  # a float parameter override
    assert ("params", "s") in _float_paths(_builtins(run_config))  # so the walk above covers it too
    for bad in (math.nan, math.inf, -math.inf):
        builtins = _replaced(_builtins(run_config), ("params", "s"), bad)
        with pytest.raises(CodecError):
            decode(msgspec.msgpack.encode(builtins), RunConfig)
    # a boolean switch is still accepted
    ok = _replaced(_builtins(run_config), ("params", "s"), True)
    assert decode(msgspec.msgpack.encode(ok), RunConfig).params == {"s": True}


@pytest.mark.parametrize("message", EXAMPLES, ids=EXAMPLE_IDS)
@pytest.mark.parametrize("schema", [0, 2, -1, SCHEMA_VERSION + 100])
def test_wrong_schema_version_is_codec_error(message: Message, schema: int) -> None:
    builtins = to_builtins(message)
    builtins["schema"] = schema
    payload = msgspec.msgpack.encode(builtins)
    with pytest.raises(CodecError, match="schema"):
        decode(payload, type(message))
    with pytest.raises(CodecError, match="schema"):
        decode_any(payload)


def test_wrong_schema_in_nested_message_is_codec_error() -> None:
    run_config = next(m for m in EXAMPLES if isinstance(m, RunConfig))
    builtins = to_builtins(run_config)
    builtins["world"]["schema"] = 2
    with pytest.raises(CodecError):
        decode(msgspec.msgpack.encode(builtins), RunConfig)


@pytest.mark.parametrize("message", EXAMPLES, ids=EXAMPLE_IDS)
def test_every_truncation_is_codec_error(message: Message) -> None:
    payload = encode(message)
    for cut in range(len(payload)):
        with pytest.raises(CodecError):
            decode(payload[:cut], type(message))
        with pytest.raises(CodecError):
            decode_any(payload[:cut])


@pytest.mark.parametrize("kind", MESSAGE_TYPES, ids=lambda k: k.__name__)
@FEW
@given(data=st.data())
def test_random_truncation_and_trailing_bytes_are_codec_errors(kind: type[Message], data: st.DataObject) -> None:
    payload = encode(data.draw(STRATEGIES[kind]))
    cut = data.draw(st.integers(min_value=0, max_value=len(payload) - 1))
    with pytest.raises(CodecError):
        decode(payload[:cut], kind)
    extra = data.draw(st.binary(min_size=1, max_size=8))
    with pytest.raises(CodecError):
        decode(payload + extra, kind)
    with pytest.raises(CodecError):
        decode_any(payload + extra)


def test_codec_error_is_a_value_error() -> None:
    assert issubclass(CodecError, ValueError)
