"""The recorder's own JSON channels: ``/world/truth`` and ``/team/architecture``."""

from __future__ import annotations

from typing import Literal

import msgspec

from protocol.messages import Contact, NonNegative, Relation, RobotId, RobotSpec, RobotTruth, Truth


class TruthRecord(msgspec.Struct, frozen=True, kw_only=True):
    """``/world/truth``: every pose at this tick and the contacts of the step into it."""

    tick: int
    t: NonNegative
    robots: list[RobotTruth]
    contacts: list[Contact] = []
    malformed: int = 0


class ArchitectureRobot(msgspec.Struct, frozen=True, kw_only=True):
    id: RobotId
    radius: float
    leader: RobotId | None
    relation: Literal["line", "column", "oblique"] | None
    d: float
    theta: float
    side: int


class ArchitectureRecord(msgspec.Struct, frozen=True, kw_only=True):
    """``/team/architecture``: who follows whom, how, from time ``t`` on."""

    t: NonNegative
    formation: str
    robots: list[ArchitectureRobot]


def truth_record(truth: Truth) -> TruthRecord:
    return TruthRecord(
        tick=truth.tick, t=truth.t_s,
        robots=truth.robots,
        contacts=truth.contacts, malformed=truth.malformed)


def architecture_record(
    t_s: float, formation: str, relations: list[Relation], robots: list[RobotSpec]
) -> ArchitectureRecord:
    radii = {r.id: r.radius for r in robots}
    return ArchitectureRecord(t=t_s, formation=formation, robots=[
        ArchitectureRobot(id=r.robot, radius=radii[r.robot], leader=r.leader, relation=r.kind,
                          d=r.d, theta=r.theta, side=r.side)
        for r in sorted(relations, key=lambda r: r.robot)])
