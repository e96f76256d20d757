"""The recording's channels pass a real viewer's own channel parser (Lichtblick's parseChannel).

``node ../shared/viewer/schema-check.cjs FILE`` runs the parser Lichtblick runs when it
opens a file, on every channel. The tests skip, saying why, only where node or
../shared/viewer (beside the repository, as CI checks it out) is absent.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import msgspec
import pytest
from jsonschema import Draft202012Validator

from deploy.runconfig import run_config, scenario_params
from deploy.runner import run_scenario
from deploy.scenario import SCENARIO_DIR, load_scenario
from protocol.codec import encode
from protocol.faults import FaultRule
from protocol.keys import Keys
from protocol.messages import (
    MESSAGE_TYPES,
    Cmd,
    Contact,
    Control,
    Diag,
    Event,
    LinkCommand,
    Relation,
    RobotTruth,
    RunConfig,
    Sense,
    State,
    TeamCommand,
    Truth,
    WorldMap,
    WorldTick,
)
from recording import schemas
from recording.recorder import Recorder
from recording.recorder_options import RecorderOptions
from recording.records import ArchitectureRecord, MapRecord, RecordedTruth, map_record, world_map

PAPER_SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("fig*.toml"))
RECORDED_TYPES = [t for t in MESSAGE_TYPES if t not in (RunConfig, WorldMap)] + [
    RecordedTruth,
    ArchitectureRecord,
    MapRecord,
]
"""What the JSON channels carry (the map as its record, the configuration in the metadata)."""


def _viewer_check(viewer_dir: Path, path: Path) -> dict[str, dict[str, str]]:
    """The viewer parser's verdict per topic."""
    if shutil.which("node") is None:
        pytest.skip("node is not installed: the viewer's channel parser cannot run")
    done = subprocess.run(
        ["node", str(viewer_dir / "schema-check.cjs"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    try:
        verdicts: dict[str, dict[str, str]] = json.loads(done.stdout)
    except json.JSONDecodeError:
        pytest.fail(f"schema-check.cjs printed no JSON (exit {done.returncode}): {done.stderr[-2000:]}")
    rejected = {topic: v["asRecorded"] for topic, v in verdicts.items() if v["asRecorded"] != "ok"}
    assert not rejected, f"the viewer rejects channels of {path.name}: {rejected}"
    assert done.returncode == 0, done.stderr
    return verdicts


# --- the schemas themselves (no node needed) ------------------------------------------


def _plain(schema: dict[str, Any], where: str) -> None:
    """The viewer's rules, walked over a schema: a plain type everywhere, no arrays of arrays."""
    assert "$ref" not in schema and "anyOf" not in schema and "prefixItems" not in schema, where
    assert schema.get("type") in schemas.PLAIN_TYPES, (where, schema.get("type"))
    if schema["type"] == "object":
        for name, field in schema.get("properties", {}).items():
            _plain(field, f"{where}.{name}")
    if schema["type"] == "array":
        assert schema["items"]["type"] != "array", where
        _plain(schema["items"], f"{where}[]")


@pytest.mark.parametrize("kind", RECORDED_TYPES, ids=lambda t: t.__name__)
def test_every_recorded_type_has_a_plain_object_schema(kind: type) -> None:
    schema = schemas.viewer_schema(kind)
    assert schema["type"] == "object" and "$defs" not in json.dumps(schema)
    _plain(schema, kind.__name__)
    Draft202012Validator.check_schema(schema)


def test_a_type_the_viewer_cannot_take_is_refused_with_its_field() -> None:
    with pytest.raises(schemas.SchemaError, match=r"WorldMap\.circles: an array of arrays"):
        schemas.viewer_schema(WorldMap)

    class Mixed(msgspec.Struct):
        value: int | str

    with pytest.raises(schemas.SchemaError, match=r"Mixed\.value: a union of 2 types"):
        schemas.viewer_schema(Mixed)


def test_enums_are_typed_tuples_are_items_of_one_type_and_nullables_optional() -> None:
    diag = schemas.viewer_schema(Diag)["properties"]
    assert diag["regime"] == {"enum": ["formation", "leader", "obstacle"], "type": "string"}
    assert diag["leader"]["type"] == "integer"
    assert "leader" not in schemas.viewer_schema(Diag)["required"]
    relation = schemas.viewer_schema(TeamCommand)["properties"]["relations"]["items"]["properties"]
    assert relation["side"]["type"] == "integer" and relation["side"]["enum"] == [-1, 1]
    target = schemas.viewer_schema(Sense)["properties"]["target"]
    assert (target["type"], target["items"]["type"], target["minItems"], target["maxItems"]) == (
        "array",
        "number",
        2,
        2,
    )


def test_a_none_is_left_out_and_the_message_still_validates_and_decodes() -> None:
    diag = Diag(
        tick=1,
        t_s=0.05,
        robot=0,
        regime="leader",
        leader=None,
        phi=0.1,
        v=0.2,
        f_obstacles=0.0,
        f_formation=0.0,
        phi_dot=0.0,
        omega=0.0,
        v_d=0.2,
        masked=0,
        compute_us=3.0,
    )
    data = schemas.encode(diag)
    assert "leader" not in json.loads(data)
    Draft202012Validator(schemas.viewer_schema(Diag)).validate(json.loads(data))
    assert msgspec.json.decode(data, type=Diag) == diag
    # a null inside a text is text, not a field
    event = Event(t_s=1.0, text="null and none")
    assert json.loads(schemas.encode(event))["text"] == "null and none"
    # the map's record goes back to the same WorldMap
    world = WorldMap(
        bounds=(-1.0, -2.0, 3.0, 4.0), circles=[(1.0, 1.0, 0.5)], polygons=[[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]]
    )
    assert world_map(msgspec.json.decode(schemas.encode(map_record(world)), type=MapRecord)) == world


# --- recordings, through the viewer's parser --------------------------------------------


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_every_channel_of_a_paper_scenario_passes_the_viewer(name: str, tmp_path: Path, viewer_dir: Path) -> None:
    scenario = load_scenario(name)
    path = tmp_path / f"{name}.mcap"
    run_scenario(scenario, scenario_params(scenario), out=path, mode="inprocess")
    verdicts = _viewer_check(viewer_dir, path)
    robots = [r.id for r in scenario.robots]
    expected = {
        "/world/truth",
        "/world/map",
        "/world/tick",
        "/team/architecture",
        "/scene",
        "/scene/arena",
        "/tf",
        "/events",
    } | {f"/robot/{rid}/{kind}" for rid in robots for kind in ("sense", "state", "cmd", "diag")}
    assert expected <= set(verdicts), expected - set(verdicts)


def test_every_message_type_a_recording_can_hold_passes_the_viewer(tmp_path: Path, viewer_dir: Path) -> None:
    """One message of each protocol type through the recorder, as from the bus."""
    scenario = load_scenario("fig9-diamond-column")
    keys = Keys("alltypes")
    config = run_config(scenario, keys.run, scenario_params(scenario))
    path = tmp_path / "alltypes.mcap"
    recorder = Recorder(path, keys, config, RecorderOptions(start_ns=1_000_000_000))
    sense = Sense(tick=0, t_s=0.0, robot=1, x=0.0, y=0.0, phi=0.0, ir_m=[0.5] * 11, target=None)
    messages = [
        (keys.tick(), WorldTick(tick=0, t_s=0.0)),
        (
            keys.world_map(),
            WorldMap(
                bounds=(-5.0, -5.0, 5.0, 5.0),
                circles=[(1.0, 1.0, 0.2)],
                polygons=[[(2.0, 2.0), (3.0, 2.0), (2.0, 3.0)]],
            ),
        ),
        (keys.state(1), State(tick=0, t_s=0.0, robot=1, x=0.0, y=0.0, phi=0.0, v=0.1)),
        (
            keys.diag(0),
            Diag(
                tick=0,
                t_s=0.0,
                robot=0,
                regime="leader",
                leader=None,
                phi=0.0,
                v=0.1,
                f_obstacles=0.0,
                f_formation=0.0,
                phi_dot=0.0,
                omega=0.0,
                v_d=0.1,
                masked=0,
                compute_us=1.0,
                field_total=[0.0] * 36,
            ),
        ),
        (
            keys.team_command(),
            TeamCommand(
                seq=1,
                tick=2,
                t_s=0.1,
                formation="column",
                relations=[Relation(robot=0), Relation(robot=1, leader=0, kind="column", d=0.5)],
                target=(3.0, 1.0),
            ),
        ),
        (
            keys.team_link(),
            LinkCommand(seq=1, tick=3, t_s=0.15, faults=[FaultRule(sender="0", receiver="1", from_s=0.15, drop=1.0)]),
        ),
        (keys.control(), Control(action="end", tick=2)),
        (keys.event(), Event(t_s=0.1, text="agent 2 is gone", level="warning")),
        (
            keys.truth(),
            Truth(
                tick=0,
                t_s=0.0,
                robots=[RobotTruth(id=1, x=0.0, y=0.0, phi=0.0, v=0.0)],
                contacts=[Contact(a=1, other="wall", index=0, x=0.0, y=0.0)],
                senses=[sense],
                cmds=[Cmd(tick=0, robot=1, v=0.1, omega=0.0)],
            ),
        ),
    ]
    covered = {type(m) for _, m in messages} | {Sense, Cmd}
    assert covered == set(MESSAGE_TYPES) - {RunConfig}  # every type a channel can carry
    for key, message in messages:
        recorder.on_message(key, encode(message))
    recorder.close()
    verdicts = _viewer_check(viewer_dir, path)
    assert {
        "/world/tick",
        "/world/map",
        "/robot/1/state",
        "/robot/0/diag",
        "/team/command",
        "/team/link",
        "/run/control",
        "/run/event",
        "/world/truth",
        "/robot/1/sense",
        "/robot/1/cmd",
    } <= set(verdicts)
