"""The recorder's own JSON records: ``/world/truth``, ``/team/architecture``, ``/world/map``, and
the events with the wall clock of their writing.

Their shapes are what a viewer's Plot and Raw Messages panels can address by
message path (``/world/truth.robots[:]{id==1}.v``): objects and arrays of
objects or numbers, never arrays of arrays (see recording/schemas.py).
"""

from __future__ import annotations

from typing import Literal

import msgspec

from protocol.messages import (
    Contact,
    Event,
    Finite,
    NonNegative,
    Positive,
    Relation,
    RobotId,
    RobotSpec,
    RobotTruth,
    Truth,
    WorldMap,
)


class TruthRecord(msgspec.Struct, frozen=True, kw_only=True):
    """``/world/truth``: every pose at this tick and the contacts of the step into it."""

    tick: int
    t: NonNegative
    robots: list[RobotTruth]
    contacts: list[Contact] = []
    malformed: int = 0


class RecordedTruth(TruthRecord, frozen=True, kw_only=True):
    """What ``/world/truth`` carries: the truth record and the wall clock of its writing."""

    wall_ns: int
    """ns since the epoch when the recorder wrote the record."""


class RecordedEvent(Event, frozen=True, kw_only=True):
    """What an event channel (``/run/event``, ``/robot/<id>/event``) carries: the event and
    the wall clock of its writing (a lockstep run that waits on a lost agent stays at one
    sim time while the wall clock runs)."""

    wall_ns: int
    """ns since the epoch when the recorder wrote the record."""


def event_record(event: Event, wall_ns: int) -> RecordedEvent:
    return RecordedEvent(**msgspec.structs.asdict(event), wall_ns=wall_ns)


class WallClock(msgspec.Struct, frozen=True, kw_only=True):
    """The wall clock of a ``/world/truth`` record (0: a file without it)."""

    wall_ns: int = 0


class ArchitectureRobot(msgspec.Struct, frozen=True, kw_only=True):
    id: RobotId
    radius: float
    leader: RobotId | None = None
    """None (left out of the JSON): the team leader."""
    relation: Literal["line", "column", "oblique"] | None = None
    d: float
    theta: float
    side: int


class ArchitectureRecord(msgspec.Struct, frozen=True, kw_only=True):
    """``/team/architecture``: who follows whom, how, from time ``t`` on."""

    t: NonNegative
    formation: str
    robots: list[ArchitectureRobot]


class Bounds(msgspec.Struct, frozen=True, kw_only=True):
    x_min: Finite
    y_min: Finite
    x_max: Finite
    y_max: Finite


class Circle(msgspec.Struct, frozen=True, kw_only=True):
    x: Finite
    y: Finite
    r: Positive


class Point(msgspec.Struct, frozen=True, kw_only=True):
    x: Finite
    y: Finite


class Polygon(msgspec.Struct, frozen=True, kw_only=True):
    points: list[Point]


class MapRecord(msgspec.Struct, frozen=True, kw_only=True):
    """``/world/map``: the arena's walls (bounds) and obstacles, as named fields."""

    bounds: Bounds
    circles: list[Circle] = []
    polygons: list[Polygon] = []


def map_record(world: WorldMap) -> MapRecord:
    x0, y0, x1, y1 = world.bounds
    return MapRecord(
        bounds=Bounds(x_min=x0, y_min=y0, x_max=x1, y_max=y1),
        circles=[Circle(x=x, y=y, r=r) for x, y, r in world.circles],
        polygons=[Polygon(points=[Point(x=x, y=y) for x, y in poly]) for poly in world.polygons],
    )


def world_map(record: MapRecord) -> WorldMap:
    """The protocol's WorldMap back from its record."""
    b = record.bounds
    return WorldMap(
        bounds=(b.x_min, b.y_min, b.x_max, b.y_max),
        circles=[(c.x, c.y, c.r) for c in record.circles],
        polygons=[[(p.x, p.y) for p in poly.points] for poly in record.polygons],
    )


def truth_record(truth: Truth, wall_ns: int) -> RecordedTruth:
    return RecordedTruth(
        tick=truth.tick,
        t=truth.t_s,
        robots=truth.robots,
        contacts=truth.contacts,
        malformed=truth.malformed,
        wall_ns=wall_ns,
    )


def architecture_record(
    t_s: float, formation: str, relations: list[Relation], robots: list[RobotSpec]
) -> ArchitectureRecord:
    radii = {r.id: r.radius for r in robots}
    team_radius = robots[0].radius if robots else 0.0  # a robot that joined live (add_robot) has the team's
    return ArchitectureRecord(
        t=t_s,
        formation=formation,
        robots=[
            ArchitectureRobot(
                id=r.robot,
                radius=radii.get(r.robot, team_radius),
                leader=r.leader,
                relation=r.kind,
                d=r.d,
                theta=r.theta,
                side=r.side,
            )
            for r in sorted(relations, key=lambda r: r.robot)
        ],
    )
