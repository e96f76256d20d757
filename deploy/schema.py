"""The scenario file's schema: every table and field, its type and its bounds (docs/scenarios.md).

One declaration, checked by msgspec in one pass over the file with the command
line's overrides already in it; deploy/scenario.py adds the checks that relate
fields to each other (geometry, phases in order, robots that exist).
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

MAX_FILE_BYTES = 1_000_000
"""A scenario file is at most 1 MB."""
MAX_DURATION_S = 3600.0
"""A run lasts at most one hour of sim time."""
MAX_ROBOTS = 1024
MAX_SENSORS = 64
MAX_RAYS = 64
"""Rays per sensor sector."""
MAX_COORD_M = 10_000.0
"""Every coordinate (arena, obstacles, poses, targets) within +-10 km."""
MAX_OBSTACLES = 10_000
MAX_FAULT_UNITS = 10_000.0
"""Largest latency or jitter (ticks in lockstep, ms in realtime)."""

Coord = Annotated[float, Meta(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Degrees = Annotated[float, Meta(ge=-360.0, le=360.0)]
Seconds = Annotated[float, Meta(ge=0.0, le=MAX_DURATION_S)]
Probability = Annotated[float, Meta(ge=0.0, le=1.0)]
Gap = Annotated[float, Meta(ge=0.0, le=100.0)]
"""A desired gap between two robot bodies (m)."""
Side = Literal[-1, 1]
Robot = Annotated[int, Meta(ge=0, lt=MAX_ROBOTS)]
Point2 = tuple[Coord, Coord]
Pose = tuple[Coord, Coord, Degrees]
Name = Annotated[str, Meta(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")]
"""A scenario name: it names the recording, so letters, digits and . _ - only."""


class Table(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """A TOML table: an unknown key is an error (with a did-you-mean)."""


class ScenarioTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    duration_s: Annotated[float, Meta(gt=0.0, le=MAX_DURATION_S)]
    name: Name | None = None
    description: Annotated[str, Meta(max_length=1000)] = ""
    figure: str | int = ""
    seed: Annotated[int, Meta(ge=0, lt=2**32)] = 1
    dt: Annotated[float, Meta(ge=0.001, le=0.5)] = 0.05


class TeamTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    count: Annotated[int, Meta(ge=1, le=MAX_ROBOTS)]
    radius: Annotated[float, Meta(gt=0.0, le=10.0)] = 0.1
    start: Annotated[list[Pose], Meta(max_length=MAX_ROBOTS)] | None = None
    start_formation: str | None = None
    start_pose: Pose = (0.0, 0.0, 0.0)
    start_d: Gap = 0.5
    start_side: Side | None = None
    start_order: Annotated[list[Robot], Meta(max_length=MAX_ROBOTS)] | None = None


class ArenaTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    bounds: tuple[Coord, Coord, Coord, Coord]
    circles: Annotated[
        list[tuple[Coord, Coord, Annotated[float, Meta(gt=0.0, le=MAX_COORD_M)]]], Meta(max_length=MAX_OBSTACLES)
    ] = []
    polygons: Annotated[
        list[Annotated[list[Point2], Meta(min_length=3, max_length=1000)]], Meta(max_length=MAX_OBSTACLES)
    ] = []
    boxes: Annotated[list[tuple[Coord, Coord, Coord, Coord]], Meta(max_length=MAX_OBSTACLES)] = []


class TargetTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    at: Point2


class SensorsTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    count: Annotated[int, Meta(ge=1, le=MAX_SENSORS)] = 11
    span_deg: Annotated[float, Meta(ge=0.0, le=360.0)] = 180.0
    sector_deg: Annotated[float, Meta(gt=0.0, le=180.0)] = 18.0
    rays: Annotated[int, Meta(ge=1, le=MAX_RAYS)] = 5
    range_m: Annotated[float, Meta(gt=0.0, le=10.0)] = 0.8
    noise_std_m: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0


class RelationTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    robot: Robot
    leader: Robot | None = None
    kind: Literal["line", "column", "oblique"] | None = None
    d: Gap | None = None
    theta_deg: Degrees = 0.0
    side: Side = 1


class PhaseTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    at_s: Seconds
    formation: str | None = None
    relations: Annotated[list[RelationTable], Meta(max_length=MAX_ROBOTS)] | None = None
    d: Gap = 0.5
    side: Side | None = None
    theta_deg: Degrees | None = None
    order: Annotated[list[Robot], Meta(max_length=MAX_ROBOTS)] | None = None
    target: Point2 | None = None
    converge_within_s: Annotated[float, Meta(gt=0.0, le=MAX_DURATION_S)] | None = None
    hold_s: Seconds = 5.0
    tolerance: Annotated[float, Meta(gt=0.0, le=10.0)] = 0.1
    judged: bool = True


class FaultTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    sender: str | int = "*"
    receiver: str | int = "*"
    from_s: Annotated[float, Meta(ge=0.0, le=1e12)] = 0.0
    until_s: Annotated[float, Meta(ge=0.0, le=1e12)] = 1e12
    drop: Probability = 0.0
    latency: Annotated[float, Meta(ge=0.0, le=MAX_FAULT_UNITS)] = 0.0
    jitter: Annotated[float, Meta(ge=0.0, le=MAX_FAULT_UNITS)] = 0.0
    burst_enter: Probability = 0.0
    burst_exit: Probability = 1.0
    duplicate: Probability = 0.0
    reorder: Probability = 0.0


class ProcessFaultTable(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    robot: Robot
    at_s: Seconds
    action: Literal["kill", "freeze", "resume", "restart"]


ParamValue = bool | float
"""A parameter's value; its bounds are the parameter table's (agents.params.Params)."""


class ScenarioFile(Table, frozen=True, kw_only=True, forbid_unknown_fields=True):
    scenario: ScenarioTable
    team: TeamTable
    arena: ArenaTable
    target: TargetTable
    phase: Annotated[list[PhaseTable], Meta(min_length=1, max_length=1000)]
    sensors: SensorsTable = SensorsTable()
    params: dict[str, ParamValue] = {}
    fault: Annotated[list[FaultTable], Meta(max_length=1000)] = []
    process_fault: Annotated[list[ProcessFaultTable], Meta(max_length=1000)] = []


TABLES: dict[str, type[Table]] = {
    "": ScenarioFile,
    "scenario": ScenarioTable,
    "team": TeamTable,
    "arena": ArenaTable,
    "target": TargetTable,
    "sensors": SensorsTable,
    "phase": PhaseTable,
    "relations": RelationTable,
    "fault": FaultTable,
    "process_fault": ProcessFaultTable,
}
"""The table a path's last named part refers to (for did-you-mean on unknown keys)."""
