"""Foxglove 3D scene from the truth stream, as foxglove-sdk messages (protobuf, their own schemas).

Two topics, because a viewer that seeks shows only the latest message of each:
``/scene`` (every tick: each robot's body, heading arrow, number, IR rays,
trail, and the leader-to-follower links) and ``/scene/arena`` (walls,
obstacles and the target: at the start, at every change and every second).
``/tf`` places a frame per robot, ``team_leader`` on the team leader and
``arena`` at the arena's centre, for cameras to follow.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from functools import cache

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CylinderPrimitive,
    Duration,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from protocol.messages import Relation, Truth, WorldMap

FRAME = "world"
LEADER_FRAME = "team_leader"
ARENA_FRAME = "arena"
TARGET_RADIUS_M = 0.25
PALETTE = [
    (0.12, 0.47, 0.71),
    (1.0, 0.5, 0.05),
    (0.17, 0.63, 0.17),
    (0.84, 0.15, 0.16),
    (0.58, 0.4, 0.74),
    (0.55, 0.34, 0.29),
    (0.89, 0.47, 0.76),
    (0.5, 0.5, 0.5),
]


def timestamp(t_ns: int) -> Timestamp:
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


@cache
def robot_color(robot: int, alpha: float = 1.0) -> Color:
    r, g, b = PALETTE[robot % len(PALETTE)]
    return Color(r=r, g=g, b=b, a=alpha)


@cache
def color(r: float, g: float, b: float, a: float) -> Color:
    return Color(r=r, g=g, b=b, a=a)


FOREVER = Duration(sec=0, nsec=0)
"""An entity's lifetime: until the next message on its topic replaces it."""


def yaw(phi: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(phi / 2), w=math.cos(phi / 2))


UPRIGHT = yaw(0.0)


def pose(x: float, y: float, z: float = 0.0, phi: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=yaw(phi) if phi else UPRIGHT)


@cache
def cylinder_size(radius: float, height: float) -> Vector3:
    return Vector3(x=2 * radius, y=2 * radius, z=height)


def _entity(stamp: Timestamp, ident: str, **primitives: object) -> SceneEntity:
    return SceneEntity(timestamp=stamp, frame_id=FRAME, id=ident, lifetime=FOREVER, **primitives)  # type: ignore[arg-type]


def disc(
    x: float, y: float, radius: float, height: float, color: Color, orientation: Quaternion = UPRIGHT
) -> CylinderPrimitive:
    """An upright cylinder of true ``radius`` standing on z = 0 (both scales 1: a straight side)."""
    return CylinderPrimitive(
        pose=Pose(position=Vector3(x=x, y=y, z=height / 2), orientation=orientation),
        size=cylinder_size(radius, height),
        bottom_scale=1.0,
        top_scale=1.0,
        color=color,
    )


def map_entities(t_ns: int, world: WorldMap, target: tuple[float, float]) -> list[SceneEntity]:
    """Walls, obstacles and the target: the ``/scene/arena`` topic."""
    x0, y0, x1, y1 = world.bounds
    grey = Color(r=0.25, g=0.25, b=0.25, a=1.0)
    walls = LinePrimitive(
        type=LinePrimitiveLineType.LineLoop,
        thickness=3.0,
        scale_invariant=True,
        points=[Point3(x=x, y=y, z=0.0) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))],
        color=grey,
    )
    circles = [disc(x, y, r, 0.2, grey) for x, y, r in world.circles]
    polygons = [
        LinePrimitive(
            type=LinePrimitiveLineType.LineLoop,
            thickness=2.0,
            scale_invariant=True,
            points=[Point3(x=x, y=y, z=0.0) for x, y in poly],
            color=grey,
        )
        for poly in world.polygons
    ]
    # a flat gold disc on the ground (no robot has the colour): the bodies stand over it
    target_mark = disc(target[0], target[1], TARGET_RADIUS_M, 0.02, Color(r=1.0, g=0.8, b=0.0, a=1.0))
    stamp = timestamp(t_ns)
    return [
        _entity(stamp, "walls", lines=[walls, *polygons]),
        _entity(stamp, "obstacles", cylinders=circles),
        _entity(stamp, "target", cylinders=[target_mark]),
    ]


def robot_entities(
    t_ns: int,
    truth: Truth,
    radii: Mapping[int, float],
    ir: Mapping[int, Sequence[float]],
    ray_angles: Sequence[float],
    ir_range: float,
    relations: Sequence[Relation],
) -> list[SceneEntity]:
    """Each robot's body, heading arrow, number and sensed IR rays; the leader-to-follower links.

    The arrow starts at the centre and ends one radius past the rim, along the heading;
    the number floats beside the body (up and to the right, sized in metres like the body),
    never over it, at any zoom.
    """
    entities = []
    stamp = timestamp(t_ns)
    where = {r.id: r for r in truth.robots}
    for r in truth.robots:
        radius = radii.get(r.id, 0.1)
        alpha = 1.0 if r.alive else 0.3
        heading = yaw(r.phi)
        body = disc(r.x, r.y, radius, 0.1, robot_color(r.id, alpha), heading)
        arrow = ArrowPrimitive(
            pose=Pose(position=Vector3(x=r.x, y=r.y, z=0.12), orientation=heading),
            shaft_length=radius * 1.4,
            shaft_diameter=radius * 0.25,
            head_length=radius * 0.6,
            head_diameter=radius * 0.6,
            color=color(0.1, 0.1, 0.1, alpha),
        )
        label = TextPrimitive(
            pose=pose(r.x + 1.6 * radius, r.y + 1.6 * radius, 0.15),
            billboard=True,
            font_size=1.2 * radius,
            text=str(r.id),
            color=robot_color(r.id, 1.0),
        )
        rays = []
        for zeta, d in zip(ray_angles, ir.get(r.id, ()), strict=False):
            if d < ir_range:
                a = r.phi + zeta
                c, s = math.cos(a), math.sin(a)
                rays += [
                    Point3(x=r.x + radius * c, y=r.y + radius * s, z=0.05),
                    Point3(x=r.x + (radius + d) * c, y=r.y + (radius + d) * s, z=0.05),
                ]
        lines = (
            [
                LinePrimitive(
                    type=LinePrimitiveLineType.LineList,
                    thickness=0.01,
                    points=rays,
                    color=color(1.0, 0.6, 0.0, 0.9),
                )
            ]
            if rays
            else []
        )
        entities.append(_entity(stamp, f"robot/{r.id}", cylinders=[body], arrows=[arrow], lines=lines, texts=[label]))
    links = []
    for rel in relations:
        if rel.leader is not None and rel.leader in where and rel.robot in where:
            lead, follower = where[rel.leader], where[rel.robot]
            links += [Point3(x=lead.x, y=lead.y, z=0.02), Point3(x=follower.x, y=follower.y, z=0.02)]
    entities.append(
        _entity(
            stamp,
            "links",
            lines=[
                LinePrimitive(
                    type=LinePrimitiveLineType.LineList,
                    thickness=0.01,
                    points=links,
                    color=color(0.4, 0.4, 0.9, 0.6),
                )
            ]
            if links
            else [],
        )
    )
    return entities


class Trail:
    """A robot's trail: its pose every half second over the last ``points`` of them."""

    def __init__(self, robot: int, points: int) -> None:
        self.ident = f"trail/{robot}"
        self.color = robot_color(robot, 0.5)
        self.points: deque[Point3] = deque(maxlen=points)

    def add(self, x: float, y: float) -> None:
        self.points.append(Point3(x=x, y=y, z=0.0))


def trail_entities(t_ns: int, trails: Mapping[int, Trail], truth: Truth) -> list[SceneEntity]:
    """Each robot's trail, drawn up to its pose now."""
    stamp = timestamp(t_ns)
    entities = []
    for r in truth.robots:
        trail = trails.get(r.id)
        if trail is None or not trail.points:
            continue
        points = [*trail.points, Point3(x=r.x, y=r.y, z=0.0)]
        line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.015, points=points, color=trail.color)
        entities.append(_entity(stamp, trail.ident, lines=[line]))
    return entities


def scene_update(entities: list[SceneEntity]) -> SceneUpdate:
    return SceneUpdate(entities=entities)


def team_leader(truth: Truth, relations: Sequence[Relation]) -> int | None:
    """The robot that follows no one (the lowest id of them, if several), among those in the truth."""
    ids = {r.id for r in truth.robots}
    leaders = sorted(rel.robot for rel in relations if rel.leader is None and rel.robot in ids)
    return leaders[0] if leaders else None


def transforms(t_ns: int, truth: Truth, relations: Sequence[Relation], world: WorldMap) -> FrameTransforms:
    """world -> robot_<id> for every robot, -> team_leader on the team leader, -> arena at its centre."""
    stamp = timestamp(t_ns)

    def frame(child: str, x: float, y: float, phi: float) -> FrameTransform:
        return FrameTransform(
            timestamp=stamp,
            parent_frame_id=FRAME,
            child_frame_id=child,
            translation=Vector3(x=x, y=y, z=0.0),
            rotation=yaw(phi),
        )

    frames = [frame(f"robot_{r.id}", r.x, r.y, r.phi) for r in truth.robots]
    leader = team_leader(truth, relations)
    if leader is not None:
        lead = next(r for r in truth.robots if r.id == leader)
        frames.append(frame(LEADER_FRAME, lead.x, lead.y, 0.0))
    x0, y0, x1, y1 = world.bounds
    frames.append(frame(ARENA_FRAME, (x0 + x1) / 2, (y0 + y1) / 2, 0.0))
    return FrameTransforms(transforms=frames)
