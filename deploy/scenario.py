"""Scenario files (TOML): loading and validation with errors that name the fix.

A bad file raises ScenarioError naming the file, the field and what to do,
with a did-you-mean suggestion for a misspelt key.  The format is documented
field by field in the README.
"""

from __future__ import annotations

import difflib
import importlib.resources
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from agents.formations import CATALOGUE, desired_position, make_column, validate_team
from agents.params import Params
from protocol.faults import FaultRule
from protocol.messages import Relation, RobotSpec, SensorSpec, WorldMap

SCENARIO_DIR = Path(str(importlib.resources.files("scenarios")))
DEFAULT_SCENARIO = "fig9-diamond-column"


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message says where and how to fix it."""


Number = (int, float)

SECTIONS: dict[str, dict[str, tuple[tuple[type, ...], bool]]] = {
    "scenario": {"name": ((str,), False), "description": ((str,), False),
                 "figure": ((str, int), False), "duration_s": (Number, True),
                 "seed": ((int,), False), "dt": (Number, False)},
    "team": {"count": ((int,), True), "radius": (Number, False), "start": ((list,), False),
             "start_formation": ((str,), False), "start_pose": ((list,), False),
             "start_d": (Number, False), "start_side": ((int,), False),
             "start_order": ((list,), False)},
    "arena": {"bounds": ((list,), True), "circles": ((list,), False),
              "polygons": ((list,), False), "boxes": ((list,), False)},
    "target": {"at": ((list,), True)},
    "sensors": {"count": ((int,), False), "span_deg": (Number, False),
                "sector_deg": (Number, False), "rays": ((int,), False),
                "range_m": (Number, False), "noise_std_m": (Number, False)},
    "phase": {"at_s": (Number, True), "formation": ((str,), False),
              "relations": ((list,), False), "d": (Number, False), "side": ((int,), False),
              "theta_deg": (Number, False), "order": ((list,), False),
              "target": ((list,), False), "converge_within_s": (Number, False),
              "hold_s": (Number, False), "tolerance": (Number, False)},
    "fault": {"sender": ((str, int), False), "receiver": ((str, int), False),
              "from_s": (Number, False), "until_s": (Number, False), "drop": (Number, False),
              "latency": (Number, False), "jitter": (Number, False),
              "burst_enter": (Number, False), "burst_exit": (Number, False),
              "duplicate": (Number, False), "reorder": (Number, False)},
    "process_fault": {"robot": ((int,), True), "at_s": (Number, True), "action": ((str,), True)},
    "relation": {"robot": ((int,), True), "leader": ((int,), False), "kind": ((str,), False),
                 "d": (Number, False), "theta_deg": (Number, False), "side": ((int,), False)},
}
TOP_LEVEL = ("scenario", "team", "arena", "target", "sensors", "params", "phase", "fault",
             "process_fault")
PROCESS_ACTIONS = ("kill", "freeze", "resume", "restart")


@dataclass(frozen=True)
class ProcessFault:
    """At ``at_s``, do ``action`` to robot ``robot``'s process (distributed modes)."""

    robot: int
    at_s: float
    action: str


@dataclass(frozen=True)
class Phase:
    """From ``at_s`` on: a formation (relations) and/or a target, measured as one phase."""

    at_s: float
    formation: str
    relations: tuple[Relation, ...]
    target: tuple[float, float] | None
    converge_within_s: float | None
    hold_s: float = 5.0
    tolerance: float = 0.1


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path | None
    text: str
    description: str
    duration_s: float
    seed: int
    dt: float
    robots: tuple[RobotSpec, ...]
    world: WorldMap
    target: tuple[float, float]
    sensors: SensorSpec
    phases: tuple[Phase, ...]
    params: dict[str, float | bool] = field(default_factory=dict)
    faults: tuple[FaultRule, ...] = ()
    process_faults: tuple[ProcessFault, ...] = ()

    @property
    def ticks(self) -> int:
        return int(round(self.duration_s / self.dt))

    def tick_of(self, t_s: float) -> int:
        return int(round(t_s / self.dt))


class _Where:
    """Builds error messages that name the file and the field."""

    def __init__(self, path: Path | None) -> None:
        self.source = str(path) if path else "<scenario text>"

    def error(self, where: str, problem: str, fix: str = "") -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {problem}" + (f". {fix}" if fix else ""))

    def check(self, where: str, table: Any, spec: dict[str, tuple[tuple[type, ...], bool]]) -> None:
        if not isinstance(table, dict):
            raise self.error(where, f"expected a table, got {type(table).__name__}")
        for key, value in table.items():
            if key not in spec:
                raise self.error(f"{where}.{key}", "unknown field", suggest(key, spec))
            types, _ = spec[key]
            if isinstance(value, bool) or not isinstance(value, types):
                names = " or ".join(t.__name__ for t in types)
                raise self.error(f"{where}.{key}", f"expected {names}, got {value!r}")
        for key, (_, required) in spec.items():
            if required and key not in table:
                raise self.error(f"{where}.{key}", "missing", f"add `{key} = ...` to [{where}]")

    def point(self, where: str, value: Any, length: int) -> tuple[float, ...]:
        if (not isinstance(value, list) or len(value) != length
                or not all(isinstance(v, Number) and not isinstance(v, bool) for v in value)):
            raise self.error(where, f"expected a list of {length} numbers, got {value!r}")
        return tuple(float(v) for v in value)


def suggest(word: str, choices: Any) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    known = ", ".join(sorted(choices))
    return f"did you mean {close[0]!r}? (known: {known})" if close else f"known: {known}"


def find_scenario(name_or_path: str) -> Path:
    """A scenario file by path, or by name in scenarios/ (with a did-you-mean)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    candidate = SCENARIO_DIR / f"{name_or_path}.toml"
    if candidate.is_file():
        return candidate
    names = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
    raise ScenarioError(f"no scenario file {name_or_path!r}: {suggest(name_or_path, names)}")


def load_scenario(name_or_path: str) -> Scenario:
    path = find_scenario(name_or_path)
    return parse_scenario(path.read_text(), path)


def paper_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def parse_scenario(text: str, path: Path | None = None) -> Scenario:
    """Parse and validate a scenario; ScenarioError names any problem."""
    w = _Where(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise w.error("TOML", str(error), "fix the syntax") from None
    for key in data:
        if key not in TOP_LEVEL:
            raise w.error(f"[{key}]", "unknown section", suggest(key, TOP_LEVEL))
    for key in ("scenario", "team", "arena", "target"):
        if key not in data:
            raise w.error(f"[{key}]", "missing section", f"add a [{key}] table")
    for key in ("scenario", "team", "arena", "target", "sensors"):
        w.check(key, data.get(key, {}), SECTIONS[key])

    meta = data["scenario"]
    dt = float(meta.get("dt", 0.05))
    duration_s = float(meta["duration_s"])
    if not (0 < dt <= 0.5):
        raise w.error("scenario.dt", f"must be in (0, 0.5] s, got {dt}")
    if duration_s <= 0:
        raise w.error("scenario.duration_s", f"must be > 0, got {duration_s}")
    params = _params(w, data.get("params", {}), dt)
    sensors = _sensors(w, data.get("sensors", {}))
    world = _arena(w, data["arena"])
    target = w.point("target.at", data["target"]["at"], 2)
    team = data["team"]
    count = team["count"]
    if not 1 <= count <= 10_000:
        raise w.error("team.count", f"must be between 1 and 10000, got {count}")
    radius = float(team.get("radius", 0.1))
    if radius <= 0:
        raise w.error("team.radius", f"must be > 0, got {radius}")
    if Params(**{"dt": dt, **params}).v_max * dt >= radius:  # type: ignore[arg-type]
        raise w.error("params.v_max", "v_max * dt must be smaller than the robot radius",
                      "lower v_max or dt")
    phases = _phases(w, data.get("phase", []), count, radius, target, duration_s)
    robots = _start(w, team, count, radius)
    faults = _faults(w, data.get("fault", []))
    process_faults = _process_faults(w, data.get("process_fault", []), count, duration_s)
    return Scenario(
        faults=faults, process_faults=process_faults,
        name=str(meta.get("name", path.stem if path else "scenario")), path=path, text=text,
        description=str(meta.get("description", "")), duration_s=duration_s,
        seed=int(meta.get("seed", 1)), dt=dt, robots=robots, world=world,
        target=(target[0], target[1]), sensors=sensors, phases=phases, params=params,
    )


def _faults(w: _Where, tables: Any) -> tuple[FaultRule, ...]:
    if not isinstance(tables, list):
        raise w.error("[[fault]]", "expected an array of tables: write [[fault]]")
    rules = []
    for k, table in enumerate(tables):
        where = f"fault[{k}]"
        w.check(where, table, SECTIONS["fault"])
        values = {key: (str(v) if key in ("sender", "receiver") else float(v))
                  for key, v in table.items()}
        try:
            rules.append(FaultRule(**values))  # type: ignore[arg-type]
        except ValueError as error:
            raise w.error(where, str(error)) from None
    return tuple(rules)


def _process_faults(w: _Where, tables: Any, count: int, duration_s: float) -> tuple[ProcessFault, ...]:
    if not isinstance(tables, list):
        raise w.error("[[process_fault]]", "expected an array of tables: write [[process_fault]]")
    faults = []
    for k, table in enumerate(tables):
        where = f"process_fault[{k}]"
        w.check(where, table, SECTIONS["process_fault"])
        if table["action"] not in PROCESS_ACTIONS:
            raise w.error(f"{where}.action", f"unknown action {table['action']!r}",
                          suggest(table["action"], PROCESS_ACTIONS))
        if not 0 <= table["robot"] < count:
            raise w.error(f"{where}.robot", f"no robot {table['robot']} in a team of {count}")
        if not 0 <= table["at_s"] < duration_s:
            raise w.error(f"{where}.at_s", f"must be within the run (0 to {duration_s} s)")
        faults.append(ProcessFault(table["robot"], float(table["at_s"]), table["action"]))
    return tuple(sorted(faults, key=lambda f: f.at_s))


def _params(w: _Where, table: Any, dt: float) -> dict[str, float | bool]:
    if not isinstance(table, dict):
        raise w.error("params", "expected a table")
    known = {f.name: f for f in fields(Params)}
    out: dict[str, float | bool] = {}
    for key, value in table.items():
        if key not in known:
            raise w.error(f"params.{key}", "unknown parameter",
                          suggest(key, known) + "; see the README's parameter table")
        default = getattr(Params(), key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise w.error(f"params.{key}", f"expected true or false, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, Number):
            raise w.error(f"params.{key}", f"expected a number, got {value!r}")
        out[key] = value if isinstance(value, bool) else float(value)
    try:
        Params(**{"dt": dt, **out})  # type: ignore[arg-type]
    except ValueError as error:
        raise w.error("params", str(error)) from None
    return out


def _sensors(w: _Where, table: dict[str, Any]) -> SensorSpec:
    count = int(table.get("count", 11))
    span = math.radians(float(table.get("span_deg", 180.0)))
    if count < 1:
        raise w.error("sensors.count", f"must be >= 1, got {count}")
    zeta = [0.0] if count == 1 else [
        -span / 2 + span * k / (count - 1) for k in range(count)]
    return SensorSpec(
        zeta=zeta, sector_width=math.radians(float(table.get("sector_deg", 18.0))),
        rays_per_sensor=int(table.get("rays", 5)), range_m=float(table.get("range_m", 0.8)),
        noise_std_m=float(table.get("noise_std_m", 0.0)),
    )


def _arena(w: _Where, table: dict[str, Any]) -> WorldMap:
    bounds = w.point("arena.bounds", table["bounds"], 4)
    if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
        raise w.error("arena.bounds", f"must be [xmin, ymin, xmax, ymax] with min < max, got {list(bounds)}")
    circles = []
    for k, c in enumerate(table.get("circles", [])):
        x, y, r = w.point(f"arena.circles[{k}]", c, 3)
        if r <= 0:
            raise w.error(f"arena.circles[{k}]", f"radius must be > 0, got {r}")
        circles.append((x, y, r))
    polygons = []
    for k, poly in enumerate(table.get("polygons", [])):
        if not isinstance(poly, list) or len(poly) < 3:
            raise w.error(f"arena.polygons[{k}]", "expected a list of at least 3 [x, y] vertices")
        polygons.append([tuple(w.point(f"arena.polygons[{k}][{i}]", v, 2)) for i, v in enumerate(poly)])
    for k, box in enumerate(table.get("boxes", [])):
        x0, y0, x1, y1 = w.point(f"arena.boxes[{k}]", box, 4)
        if not (x0 < x1 and y0 < y1):
            raise w.error(f"arena.boxes[{k}]", "expected [xmin, ymin, xmax, ymax] with min < max")
        polygons.append([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    return WorldMap(bounds=bounds, circles=circles, polygons=polygons)  # type: ignore[arg-type]


def _relations(
    w: _Where, where: str, phase: dict[str, Any], count: int, radius: float
) -> tuple[str, tuple[Relation, ...]] | None:
    d = float(phase.get("d", 0.5))
    if d < 0:
        raise w.error(f"{where}.d", f"the desired gap must be >= 0 m, got {d}")
    if phase.get("side", 1) not in (-1, 1):
        raise w.error(f"{where}.side", f"must be 1 (left) or -1 (right), got {phase['side']}")
    if "relations" in phase:
        rels = []
        for k, table in enumerate(phase["relations"]):
            w.check(f"{where}.relations[{k}]", table, SECTIONS["relation"])
            kind = table.get("kind")
            if kind not in (None, "line", "column", "oblique"):
                raise w.error(f"{where}.relations[{k}].kind", f"unknown kind {kind!r}",
                              suggest(str(kind), ("line", "column", "oblique")))
            side = table.get("side", 1)
            if side not in (-1, 1):
                raise w.error(f"{where}.relations[{k}].side", f"must be 1 (left) or -1 (right), got {side}")
            gap = float(table.get("d", d))
            if gap < 0:
                raise w.error(f"{where}.relations[{k}].d", f"the desired gap must be >= 0 m, got {gap}")
            if (kind is None) != (table.get("leader") is None):
                raise w.error(f"{where}.relations[{k}]", "a follower needs both `leader` and `kind`; "
                              "the team leader has neither")
            rels.append(Relation(
                robot=table["robot"], leader=table.get("leader"), kind=kind, d=gap,
                theta=math.radians(float(table.get("theta_deg", 0.0))), side=side))
        return str(phase.get("formation", "custom")), tuple(sorted(rels, key=lambda r: r.robot))
    if "formation" not in phase:
        return None
    name = phase["formation"]
    if name not in CATALOGUE:
        raise w.error(f"{where}.formation", f"unknown formation {name!r}", suggest(name, CATALOGUE))
    kwargs: dict[str, Any] = {}
    if "side" in phase:
        kwargs["side"] = phase["side"]
    if "theta_deg" in phase:
        kwargs["theta"] = math.radians(float(phase["theta_deg"]))
    if "order" in phase:
        kwargs["order"] = phase["order"]
    try:
        return name, tuple(CATALOGUE[name](count, d, radius, **kwargs))
    except (TypeError, ValueError) as error:
        raise w.error(where, str(error)) from None


def _phases(
    w: _Where, tables: Any, count: int, radius: float, target: tuple[float, ...],
    duration_s: float,
) -> tuple[Phase, ...]:
    if not isinstance(tables, list) or not tables:
        raise w.error("[[phase]]", "missing", "add at least one [[phase]] with at_s = 0 and a formation")
    phases: list[Phase] = []
    radii = {i: radius for i in range(count)}
    for k, table in enumerate(tables):
        where = f"phase[{k}]"
        w.check(where, table, SECTIONS["phase"])
        at_s = float(table["at_s"])
        if k == 0 and at_s != 0:
            raise w.error(f"{where}.at_s", f"the first phase must start at 0, got {at_s}")
        if phases and at_s <= phases[-1].at_s:
            raise w.error(f"{where}.at_s", "phases must be in increasing order of at_s")
        if at_s >= duration_s:
            raise w.error(f"{where}.at_s", f"starts at {at_s} s, after the run ends ({duration_s} s)")
        chosen = _relations(w, where, table, count, radius)
        if chosen is None:
            if not phases:
                raise w.error(f"{where}.formation", "the first phase needs a formation or relations")
            chosen = (phases[-1].formation, phases[-1].relations)
        try:
            validate_team(chosen[1], radii)
        except ValueError as error:
            raise w.error(where, str(error)) from None
        tgt = w.point(f"{where}.target", table["target"], 2) if "target" in table else None
        within = table.get("converge_within_s")
        phases.append(Phase(at_s=at_s, formation=chosen[0], relations=chosen[1],
                            target=(tgt[0], tgt[1]) if tgt else None,
                            converge_within_s=float(within) if within is not None else None,
                            hold_s=float(table.get("hold_s", 5.0)),
                            tolerance=float(table.get("tolerance", 0.1))))
    return tuple(phases)


def _start(w: _Where, team: dict[str, Any], count: int, radius: float) -> tuple[RobotSpec, ...]:
    if "start" in team:
        starts = team["start"]
        if len(starts) != count:
            raise w.error("team.start", f"lists {len(starts)} poses for {count} robots",
                          "give one [x, y, heading_deg] per robot")
        poses = [w.point(f"team.start[{i}]", s, 3) for i, s in enumerate(starts)]
        return tuple(RobotSpec(id=i, radius=radius, x=x, y=y, phi=math.radians(h))
                     for i, (x, y, h) in enumerate(poses))
    if "start_formation" not in team:
        raise w.error("team.start", "missing", "give `start = [[x, y, heading_deg], ...]` or "
                      "`start_formation = \"line\"` with `start_pose = [x, y, heading_deg]`")
    x0, y0, h0 = w.point("team.start_pose", team.get("start_pose", [0, 0, 0]), 3)
    name = team["start_formation"]
    d = float(team.get("start_d", 0.5))
    if name not in CATALOGUE:
        raise w.error("team.start_formation", f"unknown formation {name!r}", suggest(name, CATALOGUE))
    try:
        if name == "column" and "start_order" in team:
            rels = make_column(count, d, radius, team["start_order"])
        elif name in ("line", "square") and "start_side" in team:
            rels = CATALOGUE[name](count, d, radius, side=team["start_side"])
        else:
            rels = CATALOGUE[name](count, d, radius)
    except ValueError as error:
        raise w.error("team.start_formation", str(error)) from None
    return tuple(RobotSpec(id=i, radius=radius, x=p[0], y=p[1], phi=math.radians(h0))
                 for i, p in enumerate(place(rels, (x0, y0, math.radians(h0)), radius)))


def place(
    relations: tuple[Relation, ...] | list[Relation], leader_pose: tuple[float, float, float],
    radius: float,
) -> list[tuple[float, float]]:
    """Every robot at its desired position, all with the leader's heading."""
    by_robot = {r.robot: r for r in relations}
    positions: dict[int, tuple[float, float]] = {}

    def where(robot: int) -> tuple[float, float]:
        if robot not in positions:
            r = by_robot[robot]
            if r.leader is None:
                positions[robot] = leader_pose[0], leader_pose[1]
            else:
                xj, yj = where(r.leader)
                positions[robot] = desired_position(r, xj, yj, leader_pose[2], radius, radius)
        return positions[robot]

    return [where(i) for i in sorted(by_robot)]
