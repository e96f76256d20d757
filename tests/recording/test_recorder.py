"""The MCAP recording of an in-process run: measures, Foxglove schemas, JSON schemas, times, metadata.

One 40 s run of the Fig. 9 scenario (line, then the switch to a diamond at
t = 20 s) is recorded once for the module; every test reads that file.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message as ProtobufMessage
from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError
from mcap.reader import make_reader
from mcap.records import Metadata, Schema

from agents.params import Params
from deploy.report import report
from deploy.runconfig import run_config, scenario_params
from deploy.runner import run_scenario
from deploy.scenario import SCENARIO_DIR, Scenario, load_scenario
from protocol.codec import encode
from protocol.keys import Keys
from protocol.messages import Cmd, RobotTruth, State, Truth
from recording.reader import RecordedMessage, iter_messages, read_recording
from recording.recorder import Recorder
from recording.recorder_options import RecorderOptions

SCENARIO = "fig9-diamond-column"
DURATION_S = 40.0
ROBOTS = (0, 1, 2, 3)
VOLATILE = ("wall_s", "out", "recording", "recording_finished", "messages")
FOXGLOVE = {
    "/scene": "foxglove.SceneUpdate",
    "/scene/arena": "foxglove.SceneUpdate",
    "/tf": "foxglove.FrameTransforms",
    "/events": "foxglove.Log",
}
REQUIRED_JSON_TOPICS = (
    "/world/truth",
    "/team/architecture",
    "/robot/1/sense",
    "/robot/1/state",
    "/robot/1/cmd",
    "/robot/1/diag",
    "/world/tick",
    "/team/command",
)


@dataclass
class Recorded:
    scenario: Scenario
    path: Path
    summary: dict[str, Any]
    started_ns: int
    finished_ns: int
    messages: list[RecordedMessage]
    metadata: dict[str, dict[str, str]]

    def topic(self, topic: str) -> list[RecordedMessage]:
        return [m for m in self.messages if m.topic == topic]

    @property
    def ticks_per_second(self) -> int:
        return round(1.0 / self.scenario.dt)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    scenario = dataclasses.replace(load_scenario(SCENARIO), duration_s=DURATION_S)
    path = tmp_path_factory.mktemp("recorder") / "fig9.mcap"
    started_ns = time.time_ns()
    result = run_scenario(scenario, scenario_params(scenario), out=path, mode="inprocess")
    finished_ns = time.time_ns()
    messages: list[RecordedMessage] = []
    metadata: dict[str, dict[str, str]] = {}
    for item in iter_messages(path):
        if isinstance(item, Metadata):
            metadata[item.name] = dict(item.metadata)
        else:
            messages.append(item)
    return Recorded(scenario, path, result.summary, started_ns, finished_ns, messages, metadata)


def _without(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in VOLATILE}


# --- the measures -----------------------------------------------------------------


def test_report_gives_the_live_runs_measures(recorded: Recorded) -> None:
    live = recorded.summary
    recovered = report(recorded.path)
    assert live["ticks"] == recorded.scenario.ticks == 800
    assert recovered["ticks"] == live["ticks"]
    assert recovered["collisions"] == live["collisions"]
    assert recovered["min_separation_m"] == live["min_separation_m"]
    assert [p["formation"] for p in live["phases"]] == ["line", "diamond"]
    assert recovered["phases"] == live["phases"]
    assert _without(recovered) == _without(live)
    assert recovered["complete"] is True
    assert recovered["recording"] == str(recorded.path)


# --- Foxglove channels: protobuf with their own FileDescriptorSet ------------------


def _message_class(schema: Schema) -> type[ProtobufMessage]:
    descriptors = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for file in descriptors.file:
        pool.Add(file)
    message_class: type[ProtobufMessage] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return message_class


@pytest.fixture(scope="module")
def decoded(recorded: Recorded) -> dict[str, list[tuple[RecordedMessage, Any]]]:
    """Every Foxglove-typed message decoded with the class built from its channel's schema."""
    classes: dict[str, type[ProtobufMessage]] = {}
    out: dict[str, list[tuple[RecordedMessage, Any]]] = defaultdict(list)
    for m in recorded.messages:
        if m.topic not in FOXGLOVE:
            continue
        assert m.encoding == "protobuf", m.topic
        assert m.schema is not None and m.schema.encoding == "protobuf", m.topic
        assert m.schema.name == FOXGLOVE[m.topic], m.topic
        if m.topic not in classes:
            classes[m.topic] = _message_class(m.schema)
        message = classes[m.topic].FromString(m.data)
        # every byte is accounted for by the schema: no unknown fields, same encoding back
        assert message.SerializeToString() == m.data, m.topic
        out[m.topic].append((m, message))
    return dict(out)


def _ns(stamp: Any) -> int:
    return int(stamp.seconds) * 1_000_000_000 + int(stamp.nanos)


def _truth_by_log_time(recorded: Recorded) -> dict[int, dict[str, Any]]:
    return {m.log_time: json.loads(m.data) for m in recorded.topic("/world/truth")}


def test_every_foxglove_topic_is_present_and_decodes(
    recorded: Recorded, decoded: dict[str, list[tuple[RecordedMessage, Any]]]
) -> None:
    ticks = recorded.scenario.ticks + 1
    assert set(decoded) == set(FOXGLOVE)
    assert len(decoded["/scene"]) == ticks
    assert len(decoded["/tf"]) == ticks
    assert len(decoded["/events"]) >= 2


def test_scene_has_every_robot_as_a_disc_with_heading_label_and_trail(
    recorded: Recorded, decoded: dict[str, list[tuple[RecordedMessage, Any]]]
) -> None:
    truths = _truth_by_log_time(recorded)
    radius = {r.id: r.radius for r in recorded.scenario.robots}
    for m, update in decoded["/scene"]:
        truth = truths[m.log_time]
        where = {r["id"]: r for r in truth["robots"]}
        entities = {e.id: e for e in update.entities}
        assert not {"walls", "obstacles", "target"} & set(entities), truth["tick"]  # on /scene/arena
        for rid in ROBOTS:
            entity = entities[f"robot/{rid}"]
            x, y, phi = where[rid]["x"], where[rid]["y"], where[rid]["phi"]
            assert entity.frame_id == "world"
            assert _ns(entity.timestamp) == m.log_time
            assert len(entity.cylinders) == 1, (truth["tick"], rid)
            body = entity.cylinders[0]
            # a straight-sided disc of the true radius (scales 0 draw nothing in a viewer)
            assert (body.bottom_scale, body.top_scale) == (1.0, 1.0)
            assert body.size.x == body.size.y == pytest.approx(2 * radius[rid])
            assert body.size.z > 0
            assert body.pose.position.x == pytest.approx(x)
            assert body.pose.position.y == pytest.approx(y)
            # the heading: an arrow from the centre, along phi, reaching past the rim
            (arrow,) = entity.arrows
            assert (arrow.pose.position.x, arrow.pose.position.y) == pytest.approx((x, y))
            assert arrow.pose.orientation.z == pytest.approx(math.sin(phi / 2))
            assert arrow.pose.orientation.w == pytest.approx(math.cos(phi / 2))
            assert arrow.shaft_length + arrow.head_length > radius[rid]
            # the number beside the body, not over it
            (label,) = entity.texts
            assert label.text == str(rid)
            assert math.dist((label.pose.position.x, label.pose.position.y), (x, y)) > radius[rid]
            # the trail in every message, ending at the pose now
            if truth["tick"] > 0:
                trail = entities[f"trail/{rid}"].lines[0].points
                assert len(trail) >= 2
                assert (trail[-1].x, trail[-1].y) == pytest.approx((x, y))
        assert "links" in entities


def test_the_arena_is_on_its_own_topic_at_the_start_and_every_second(
    recorded: Recorded, decoded: dict[str, list[tuple[RecordedMessage, Any]]]
) -> None:
    start_ns = recorded.topic("/world/truth")[0].log_time
    world = recorded.scenario.world
    x0, y0, x1, y1 = world.bounds
    times = []
    for m, update in decoded["/scene/arena"]:
        times.append(m.log_time - start_ns)
        entities = {e.id: e for e in update.entities}
        assert set(entities) == {"walls", "obstacles", "target"}
        corners = {(p.x, p.y) for p in entities["walls"].lines[0].points}
        assert corners == {(x0, y0), (x1, y0), (x1, y1), (x0, y1)}
        discs = entities["obstacles"].cylinders
        assert len(discs) == len(world.circles)
        for disc, (cx, cy, r) in zip(discs, world.circles, strict=True):
            assert (disc.bottom_scale, disc.top_scale) == (1.0, 1.0)
            assert (disc.pose.position.x, disc.pose.position.y) == pytest.approx((cx, cy))
            assert disc.size.x == pytest.approx(2 * r)
        (mark,) = entities["target"].cylinders  # flat, under the bodies (0.1 m tall)
        assert (mark.pose.position.x, mark.pose.position.y) == pytest.approx(recorded.scenario.target)
        assert mark.pose.position.z + mark.size.z / 2 < 0.1 and (mark.bottom_scale, mark.top_scale) == (1, 1)
    # at the start (and when the world's map comes), then every second: a seek shows the
    # latest message of each topic, so one is never more than a second old
    assert times[0] == 0 and times == sorted(times)
    assert sorted(set(times)) == [k * 1_000_000_000 for k in range(int(DURATION_S) + 1)]
    assert len(times) <= int(DURATION_S) + 2


def test_tf_has_every_robot_as_a_child_of_world(
    recorded: Recorded, decoded: dict[str, list[tuple[RecordedMessage, Any]]]
) -> None:
    truths = _truth_by_log_time(recorded)
    for m, message in decoded["/tf"]:
        where = {r["id"]: r for r in truths[m.log_time]["robots"]}
        children = {t.child_frame_id: t for t in message.transforms}
        assert sorted(children) == ["arena", *[f"robot_{rid}" for rid in ROBOTS], "team_leader"]
        # the frames cameras follow: the team leader (robot 0 in Fig. 9) and the arena's centre
        leader, arena = children["team_leader"].translation, children["arena"].translation
        assert (leader.x, leader.y) == pytest.approx((where[0]["x"], where[0]["y"]))
        x0, y0, x1, y1 = recorded.scenario.world.bounds
        assert (arena.x, arena.y) == pytest.approx(((x0 + x1) / 2, (y0 + y1) / 2))
        for rid in ROBOTS:
            transform = children[f"robot_{rid}"]
            assert transform.parent_frame_id == "world"
            assert _ns(transform.timestamp) == m.log_time
            assert transform.translation.x == pytest.approx(where[rid]["x"])
            assert transform.translation.y == pytest.approx(where[rid]["y"])
            assert transform.rotation.z == pytest.approx(math.sin(where[rid]["phi"] / 2))
            assert transform.rotation.w == pytest.approx(math.cos(where[rid]["phi"] / 2))


def test_events_log_the_start_and_the_switch_to_diamond(
    recorded: Recorded, decoded: dict[str, list[tuple[RecordedMessage, Any]]]
) -> None:
    start_ns = recorded.topic("/world/truth")[0].log_time
    lines = [(m.log_time, _ns(log.timestamp), log.message) for m, log in decoded["/events"]]
    for log_time, stamp, _ in lines:
        assert stamp == log_time
    assert lines[0][2].startswith(f"run {SCENARIO}-1: scenario {SCENARIO}, seed 1, 4 robots")
    switches = [(t, text) for t, _, text in lines if text.startswith("formation switch")]
    assert switches == [(start_ns + 20 * 1_000_000_000, "formation switch to diamond")]


# --- JSON channels: each message valid against its own channel's JSON Schema --------


def test_every_json_channel_validates_against_its_own_schema(recorded: Recorded) -> None:
    validators: dict[str, Draft202012Validator] = {}
    counts: Counter[str] = Counter()
    for m in recorded.messages:
        if m.topic in FOXGLOVE:
            continue
        assert m.encoding == "json", m.topic
        assert m.schema is not None and m.schema.encoding == "jsonschema", m.topic
        assert m.schema.name.startswith("formations."), m.topic
        validator = validators.get(m.topic)
        if validator is None:
            schema = json.loads(m.schema.data)
            Draft202012Validator.check_schema(schema)
            validator = validators[m.topic] = Draft202012Validator(schema)
        validator.validate(json.loads(m.data))
        counts[m.topic] += 1
    for topic in REQUIRED_JSON_TOPICS:
        assert counts[topic] > 0, f"no messages on {topic}"
    ticks = recorded.scenario.ticks + 1
    every = round(Params().diag_period_s / recorded.scenario.dt)
    diag_ticks = [k for k in range(ticks) if k % every == 0 or k == ticks - 1]
    assert every > 1 and len(diag_ticks) < ticks  # the period is really in force
    for rid in ROBOTS:
        for kind in ("sense", "state", "cmd"):
            assert counts[f"/robot/{rid}/{kind}"] == ticks, (rid, kind)
        diags = [json.loads(m.data)["tick"] for m in recorded.topic(f"/robot/{rid}/diag")]
        assert diags == diag_ticks, rid  # every diag_period_s, and the last tick
    assert counts["/world/truth"] == counts["/world/tick"] == ticks
    # the schemas are not vacuous: a truth with a text tick or no robots is rejected
    truth = json.loads(recorded.topic("/world/truth")[0].data)
    for broken in ({**truth, "tick": "0"}, {k: v for k, v in truth.items() if k != "robots"}):
        with pytest.raises(ValidationError):
            validators["/world/truth"].validate(broken)


def test_architecture_at_the_start_and_at_the_switch(recorded: Recorded) -> None:
    messages = recorded.topic("/team/architecture")
    records = [json.loads(m.data) for m in messages]
    assert [r["t"] for r in records] == [0.0, 20.0]
    assert [r["formation"] for r in records] == ["line", "diamond"]
    start_ns = recorded.topic("/world/truth")[0].log_time
    assert [m.log_time - start_ns for m in messages] == [0, 20 * 1_000_000_000]
    radius = {r.id: r.radius for r in recorded.scenario.robots}
    for record, phase in zip(records, recorded.scenario.phases[:2], strict=True):
        expected = [  # a None is left out of the JSON (viewers take no nullable fields)
            {
                k: v
                for k, v in {
                    "id": rel.robot,
                    "radius": radius[rel.robot],
                    "leader": rel.leader,
                    "relation": rel.kind,
                    "d": rel.d,
                    "theta": rel.theta,
                    "side": rel.side,
                }.items()
                if v is not None
            }
            for rel in sorted(phase.relations, key=lambda rel: rel.robot)
        ]
        assert record["robots"] == expected
    diamond = {r["id"]: r for r in records[1]["robots"]}
    assert "leader" not in diamond[0] and "relation" not in diamond[0]
    assert all(diamond[rid]["leader"] is not None for rid in (1, 2, 3))
    # the same from the reader
    assert [a.formation for a in read_recording(recorded.path).architectures] == ["line", "diamond"]


def test_team_command_records_the_schedule(recorded: Recorded) -> None:
    # the whole schedule goes out before tick 0, each command effective at its tick
    commands = [json.loads(m.data) for m in recorded.topic("/team/command")]
    assert [(c["formation"], c["tick"], c["t_s"]) for c in commands] == [("diamond", 400, 20.0), ("column", 1200, 60.0)]


# --- times ---------------------------------------------------------------------


def test_log_times_are_sim_time_from_the_wall_clock_start(recorded: Recorded) -> None:
    truths = recorded.topic("/world/truth")
    first = truths[0].log_time
    assert recorded.started_ns - 1_000_000_000 <= first <= recorded.started_ns + 3_000_000_000
    assert [json.loads(m.data)["tick"] for m in truths] == list(range(recorded.scenario.ticks + 1))
    dt_ns = round(recorded.scenario.dt * 1e9)
    assert dt_ns == 50_000_000
    for k, m in enumerate(truths):
        assert m.log_time - first == k * dt_ns, k
    # every message of a tick carries that tick's sim time
    for m in recorded.messages:
        data = json.loads(m.data) if m.encoding == "json" else None
        if data is not None and "tick" in data and m.topic != "/team/command":
            assert m.log_time - first == data["tick"] * dt_ns, (m.topic, data["tick"])
    # the run's metadata names the same anchor
    assert int(recorded.metadata["run"]["start_ns"]) == first


def test_truth_records_carry_the_wall_clock_non_decreasing(recorded: Recorded) -> None:
    truths = [json.loads(m.data) for m in recorded.messages if m.topic == "/world/truth"]
    wall = [t["wall_ns"] for t in truths]
    assert all(a <= b for a, b in zip(wall, wall[1:], strict=False))
    assert recorded.started_ns <= wall[0]
    assert wall[-1] <= recorded.finished_ns
    # a 40 s simulation runs faster than real time: the wall clock and sim time differ
    assert wall[-1] - wall[0] < (truths[-1]["t"] - truths[0]["t"]) * 1e9
    # foxglove-sdk's writer takes one time per message: the publish time is the log time
    assert all(m.publish_time == m.log_time for m in recorded.messages)


# --- metadata ------------------------------------------------------------------------


def test_metadata_scenario_run_faults_versions(recorded: Recorded) -> None:
    meta = recorded.metadata
    assert set(meta) >= {"scenario", "run", "faults", "versions"}
    assert meta["scenario"]["name"] == SCENARIO
    assert meta["scenario"]["text"] == (SCENARIO_DIR / f"{SCENARIO}.toml").read_text()
    assert meta["run"]["seed"] == "1"
    assert meta["run"]["mode"] == "inprocess"
    assert float(meta["run"]["dt"]) == recorded.scenario.dt
    assert float(meta["run"]["duration_s"]) == DURATION_S
    assert meta["faults"] == {"count": "0"}
    versions = meta["versions"]
    assert versions["mcap"] == importlib_metadata.version("mcap")
    assert versions["eclipse-zenoh"] == importlib_metadata.version("eclipse-zenoh")
    assert read_recording(recorded.path).config.seed == 1


# --- the file ------------------------------------------------------------------------


def test_the_file_is_indexed_and_complete(recorded: Recorded) -> None:
    with open(recorded.path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        statistics = summary.statistics
        assert statistics is not None
        assert statistics.message_count == len(recorded.messages)
        assert statistics.metadata_count == len(recorded.metadata) == 4
        assert statistics.channel_count == len({m.topic for m in recorded.messages})
        by_topic = Counter(m.topic for m in recorded.messages)
        assert {summary.channels[c].topic: n for c, n in statistics.channel_message_counts.items()} == by_topic
        assert statistics.chunk_count == len(summary.chunk_indexes) >= int(DURATION_S)
        assert statistics.message_start_time == recorded.messages[0].log_time
        assert statistics.message_end_time == max(m.log_time for m in recorded.messages)
        # the index reads back the same messages, by topic
        indexed = sum(1 for _ in reader.iter_messages(topics=["/world/truth"]))
        assert indexed == by_topic["/world/truth"]
    assert read_recording(recorded.path).complete


# --- the recorder on its own -----------------------------------------------------------


def test_a_malformed_payload_is_a_warning_event_not_a_record(tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIO)
    keys = Keys("malformed")
    config = run_config(scenario, keys.run, scenario_params(scenario))
    path = tmp_path / "malformed.mcap"
    recorder = Recorder(path, keys, config, RecorderOptions(start_ns=1_000_000_000))
    recorder.on_message(keys.sense(1), b"\xc1 not msgpack")
    recorder.on_message(keys.cmd(2), encode(Cmd(tick=3, robot=2, v=0.1, omega=0.0)))
    recorder.close()
    recorder.close()  # twice is safe
    recorder.on_message(keys.cmd(2), encode(Cmd(tick=4, robot=2, v=0.1, omega=0.0)))  # ignored
    assert recorder.malformed == 1
    messages = [m for m in iter_messages(path) if isinstance(m, RecordedMessage)]
    assert [m.topic for m in messages] == ["/team/architecture", "/scene/arena", "/events", "/events", "/robot/2/cmd"]
    log_class = _message_class(messages[3].schema)  # type: ignore[arg-type]
    warning = log_class.FromString(messages[3].data)
    assert log_class.DESCRIPTOR.fields_by_name["level"].enum_type.values_by_number[warning.level].name == "WARNING"
    assert warning.message.startswith("malformed message on robot/1/sense")
    assert messages[4].log_time == 1_000_000_000 + 3 * 50_000_000  # a cmd's time is its tick's
    assert json.loads(messages[4].data)["tick"] == 3
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 5


def test_the_state_a_command_carries_is_recorded_on_its_robots_channel(tmp_path: Path) -> None:
    """The truth's commands carry their robots' states: each written on ``/robot/<id>/state``
    (and the command on its own channel without it); a state of another robot or tick is
    counted as malformed and not written."""
    scenario = load_scenario(SCENARIO)
    keys = Keys("relayed")
    config = run_config(scenario, keys.run, scenario_params(scenario))
    path = tmp_path / "relayed.mcap"
    recorder = Recorder(path, keys, config, RecorderOptions(start_ns=1_000_000_000))
    own = State(tick=3, t_s=0.15, robot=1, x=1.0, y=2.0, phi=0.5, v=0.2)
    forged = State(tick=3, t_s=0.15, robot=0, x=9.0, y=9.0, phi=0.0, v=0.0)  # robot 2's command, robot 0's state
    truth = Truth(
        tick=3,
        t_s=0.15,
        robots=[RobotTruth(id=r, x=0.0, y=0.0, phi=0.0, v=0.0, alive=True) for r in ROBOTS],
        cmds=[
            Cmd(tick=3, robot=1, v=0.2, omega=0.1, state=own),
            Cmd(tick=3, robot=2, v=0.2, omega=0.1, state=forged),
        ],
    )
    recorder.on_message(keys.truth(), encode(truth))
    recorder.close()
    assert recorder.malformed == 1
    messages = {m.topic: m for m in iter_messages(path) if isinstance(m, RecordedMessage)}
    assert json.loads(messages["/robot/1/state"].data) == {
        "type": "state",
        "schema": 1,
        "tick": 3,
        "t_s": 0.15,
        "robot": 1,
        "x": 1.0,
        "y": 2.0,
        "phi": 0.5,
        "v": 0.2,
    }
    assert "/robot/0/state" not in messages and "/robot/2/state" not in messages
    for robot in (1, 2):
        assert "state" not in json.loads(messages[f"/robot/{robot}/cmd"].data)
