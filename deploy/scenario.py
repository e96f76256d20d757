"""Scenario files (TOML): loading and validation with errors that name the fix.

The file and the command line's overrides are validated together, in one pass:
first the schema (deploy/schema.py: types and bounds), then the checks that
relate fields (geometry, phases, robots).  A bad input raises ScenarioError
naming the file (or the option), the field and what to do, with a did-you-mean
for a misspelt key.  The format is documented field by field in docs/scenarios.md.
"""

from __future__ import annotations

import difflib
import importlib.resources
import itertools
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import msgspec

from agents.formations import CATALOGUE, desired_position, make_column, validate_team
from agents.params import Params
from deploy import schema
from deploy.schema import ArenaTable, PhaseTable, ScenarioFile, SensorsTable, TeamTable
from protocol.faults import FaultRule
from protocol.messages import Relation, RobotSpec, SensorSpec, WorldMap
from world.arena import make_arena

SCENARIO_DIR = Path(str(importlib.resources.files("scenarios")))
DEFAULT_SCENARIO = "fig9-diamond-column"
PROCESS_ACTIONS = ("kill", "freeze", "resume", "restart")


class ScenarioError(ValueError):
    """A scenario file that cannot be run; the message says where and how to fix it."""


@dataclass(frozen=True)
class Override:
    """A command-line value that replaces (or, for ``fault``, adds) a field of the file.

    ``field`` is the dotted field path (``scenario.duration_s``, ``params.q_heading``,
    ``fault`` to add a [[fault]] table); ``origin`` names the option in errors.
    """

    field: str
    value: Any
    origin: str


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
    judged: bool = True
    """False: measured and shown, but the run's verdict does not depend on it (e.g. a passage
    through corridors narrower than the formation, where it must break)."""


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
    """The file's [params] and the --set overrides (``dt`` is the scenario's own field)."""
    faults: tuple[FaultRule, ...] = ()
    process_faults: tuple[ProcessFault, ...] = ()
    overrides: tuple[Override, ...] = ()
    """The overrides this scenario was validated with, over ``text`` (``with_`` adds to them)."""

    @property
    def ticks(self) -> int:
        return int(round(self.duration_s / self.dt))

    def tick_of(self, t_s: float) -> int:
        return int(round(t_s / self.dt))

    def with_(self, **changes: Any) -> Scenario:
        """This scenario changed in code, validated as the file is (deploy/scenario_edit.py)."""
        from deploy.scenario_edit import edit

        return edit(self, **changes)


class _Where:
    """Builds error messages that name the file (or the overriding option) and the field."""

    def __init__(self, path: Path | None, overrides: Sequence[Override] = ()) -> None:
        self.source = str(path) if path else "<scenario text>"
        self.overrides = list(overrides)

    def origin(self, where: str) -> str:
        for o in reversed(self.overrides):
            if where == o.field or where.startswith(o.field + ".") or where.startswith(o.field + "["):
                return f"{o.origin} (over {self.source})"
        return self.source

    def error(self, where: str, problem: str, fix: str = "") -> ScenarioError:
        return ScenarioError(f"{self.origin(where)}: {where}: {problem}" + (f". {fix}" if fix else ""))

    def schema_error(self, error: msgspec.ValidationError, data: Any = None) -> ScenarioError:
        """A msgspec validation error as a ScenarioError: the field path, the problem, the fix."""
        text = str(error)
        match = re.match(r"(?s)(.*?)(?: - at `\$(.*)`)?$", text)
        problem, at = (match.group(1), match.group(2) or "") if match else (text, "")
        where = at.lstrip(".")
        table = schema.TABLES.get(re.sub(r"\[\d+\]", "", where).rsplit(".", 1)[-1], ScenarioFile)
        if where.startswith("params."):
            table = ScenarioFile
        known = table.__struct_fields__
        if (m := re.match(r"Object contains unknown field `(.*)`", problem)) is not None:
            key = m.group(1)
            if not where:
                return self.error(f"[{key}]", "unknown section", suggest(key, known))
            return self.error(f"{where}.{key}", "unknown field", suggest(key, known))
        if (m := re.match(r"Object missing required field `(.*)`", problem)) is not None:
            key = m.group(1)
            if not where:
                fix = (
                    "add at least one [[phase]] with at_s = 0 and a formation"
                    if key == "phase"
                    else f"add a [{key}] table"
                )
                return self.error(f"[{key}]", "missing section", fix)
            return self.error(f"{where}.{key}", "missing", f"add `{key} = ...` to [{where}]")
        problem = problem.replace("`", "")
        problem = problem[:1].lower() + problem[1:]
        found = _lookup(data, where)
        if found is not _MISSING and ", got" not in problem:
            problem += f", got {found!r}"
        fix = "see docs/scenarios.md for its type and bounds"
        if where in ("phase", "fault", "process_fault") and "object" in problem:
            fix = f"write [[{where}]] (an array of tables)"
        return self.error(where or "TOML", problem, fix)


_MISSING = object()


def _lookup(data: Any, where: str) -> Any:
    """The value at a field path such as ``phase[1].target[0]`` (``_MISSING`` if none)."""
    for name, index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", where):
        try:
            data = data[name] if name else data[int(index)]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return data


def suggest(word: str, choices: Any) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    known = ", ".join(sorted(choices))
    return f"did you mean {close[0]!r}? (known: {known})" if close else f"known: {known}"


def find_scenario(name_or_path: str) -> Path:
    """A scenario file by path, or by name in scenarios/ (with a did-you-mean)."""
    path = Path(name_or_path)
    try:
        if path.is_file():
            return path
        if path.exists():
            raise ScenarioError(f"{path}: not a regular file: give a scenario (.toml) file")
    except OSError as error:
        raise ScenarioError(f"{path}: cannot read it ({error.strerror})") from None
    candidate = SCENARIO_DIR / f"{name_or_path}.toml"
    if "/" not in name_or_path and candidate.is_file():
        return candidate
    names = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
    raise ScenarioError(f"no scenario file {name_or_path!r}: {suggest(name_or_path, names)}")


def read_text(path: Path) -> str:
    """A scenario file's text: at most schema.MAX_FILE_BYTES of UTF-8."""
    try:
        with open(path, "rb") as stream:
            data = stream.read(schema.MAX_FILE_BYTES + 1)
    except OSError as error:
        raise ScenarioError(f"{path}: cannot read it ({error.strerror})") from None
    if len(data) > schema.MAX_FILE_BYTES:
        raise ScenarioError(
            f"{path}: larger than {schema.MAX_FILE_BYTES:,} bytes: a scenario is a short TOML text file"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ScenarioError(
            f"{path}: not UTF-8 text (byte {error.start}): give a TOML scenario file, saved as UTF-8"
        ) from None


def load_scenario(name_or_path: str, overrides: Sequence[Override] = ()) -> Scenario:
    path = find_scenario(name_or_path)
    return parse_scenario(read_text(path), path, overrides)


def paper_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def _apply(data: dict[str, Any], overrides: Sequence[Override]) -> list[Override]:
    """Put the overrides into the parsed file; returns them with the paths they took."""
    placed = []
    for o in overrides:
        section, _, key = o.field.partition(".")
        if section.endswith("[]"):  # a whole array of tables, replaced
            data[section[:-2]] = list(o.value)
            placed.append(Override(section[:-2], o.value, o.origin))
            continue
        if not key:  # an added table of an array ([[fault]])
            tables = data.setdefault(section, [])
            if isinstance(tables, list):
                placed.append(Override(f"{section}[{len(tables)}]", o.value, o.origin))
                tables.append(o.value)
            continue
        indexed = re.fullmatch(r"(\w+)\[(\d+)\]", section)  # a field of one table of an array
        if indexed is not None:
            tables = data.get(indexed.group(1))
            index = int(indexed.group(2))
            table = tables[index] if isinstance(tables, list) and index < len(tables) else None
        else:
            table = data.setdefault(section, {})
        if isinstance(table, dict):
            if o.value is None:  # None removes the field (TOML has no null)
                table.pop(key, None)
            else:
                table[key] = o.value
            placed.append(o)
    return placed


def parse_scenario(text: str, path: Path | None = None, overrides: Sequence[Override] = ()) -> Scenario:
    """Parse and validate a scenario with its overrides, in one pass; ScenarioError names any problem."""
    w = _Where(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise w.error("TOML", str(error), "fix the syntax") from None
    w.overrides = _apply(data, overrides)
    try:
        spec = msgspec.convert(data, ScenarioFile)
    except msgspec.ValidationError as error:
        raise w.schema_error(error, data) from None
    cut = any(o.field == "scenario.duration_s" for o in w.overrides)
    meta = spec.scenario
    dt, duration_s = meta.dt, meta.duration_s
    if duration_s < dt:
        raise w.error("scenario.duration_s", f"{duration_s} s is shorter than one tick ({dt} s)")
    params = _params(w, spec.params, dt)
    radius, count = spec.team.radius, spec.team.count
    if Params(**{"dt": dt, **params}).v_max * dt >= radius:  # type: ignore[arg-type]
        raise w.error("params.v_max", "v_max * dt must be smaller than the robot radius", "lower v_max or dt")
    sensors = _sensors(spec.sensors)
    world = _arena(w, spec.arena)
    target = _inside(w, "target.at", spec.target.at, world, 0.0)
    phases = _phases(w, spec.phase, count, radius, world, duration_s, cut)
    robots = _start(w, spec.team)
    _free(w, robots, world)
    faults = _faults(w, spec.fault)
    process_faults = _process_faults(w, spec.process_fault, count, duration_s, cut)
    stem = re.sub(r"[^A-Za-z0-9._-]", "_", path.stem) if path else "scenario"
    return Scenario(
        faults=faults,
        process_faults=process_faults,
        name=meta.name or stem,
        path=path,
        text=text,
        description=meta.description,
        duration_s=duration_s,
        seed=meta.seed,
        dt=dt,
        robots=robots,
        world=world,
        target=target,
        sensors=sensors,
        phases=phases,
        params=params,
        overrides=tuple(overrides),
    )


def _faults(w: _Where, tables: Sequence[schema.FaultTable]) -> tuple[FaultRule, ...]:
    rules = []
    for k, table in enumerate(tables):
        values = {f: getattr(table, f) for f in table.__struct_fields__}
        values["sender"], values["receiver"] = str(table.sender), str(table.receiver)
        try:
            rules.append(FaultRule(**values))
        except ValueError as error:
            raise w.error(f"fault[{k}]", str(error)) from None
    return tuple(rules)


def _process_faults(
    w: _Where,
    tables: Sequence[schema.ProcessFaultTable],
    count: int,
    duration_s: float,
    cut: bool,
) -> tuple[ProcessFault, ...]:
    faults = []
    for k, table in enumerate(tables):
        where = f"process_fault[{k}]"
        if not table.robot < count:
            raise w.error(f"{where}.robot", f"no robot {table.robot} in a team of {count}")
        if table.at_s >= duration_s:
            if cut:  # the run was shortened on the command line: this fault falls after it
                continue
            raise w.error(f"{where}.at_s", f"must be within the run (0 to {duration_s} s)")
        faults.append(ProcessFault(table.robot, float(table.at_s), table.action))
    return tuple(sorted(faults, key=lambda f: f.at_s))


def _params(w: _Where, table: dict[str, float | bool], dt: float) -> dict[str, float | bool]:
    known = {f.name: f for f in fields(Params)}
    out: dict[str, float | bool] = {}
    for key, value in table.items():
        if key == "dt":
            raise w.error("params.dt", "dt is the scenario's field", "set `dt = ...` in [scenario]")
        if key not in known:
            raise w.error(f"params.{key}", "unknown parameter", suggest(key, known) + "; see `formations params`")
        default = getattr(Params(), key)
        if isinstance(default, bool) and not isinstance(value, bool):
            raise w.error(f"params.{key}", f"expected true or false, got {value!r}")
        if not isinstance(default, bool) and isinstance(value, bool):
            raise w.error(f"params.{key}", f"expected a number, got {str(value).lower()}")
        out[key] = value
    try:
        Params(**{"dt": dt, **out})  # type: ignore[arg-type]
    except ValueError as error:
        named = re.search(r"parameter (\w+)", str(error))
        raise w.error(
            f"params.{named.group(1)}" if named else "params",
            str(error),
            "give a finite number in the parameter's range (`formations params`)",
        ) from None
    return out


def _sensors(table: SensorsTable) -> SensorSpec:
    count, span = table.count, math.radians(table.span_deg)
    zeta = [0.0] if count == 1 else [-span / 2 + span * k / (count - 1) for k in range(count)]
    return SensorSpec(
        zeta=zeta,
        sector_width=math.radians(table.sector_deg),
        rays_per_sensor=table.rays,
        range_m=table.range_m,
        noise_std_m=table.noise_std_m,
    )


def _arena(w: _Where, table: ArenaTable) -> WorldMap:
    bounds = table.bounds
    if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
        raise w.error("arena.bounds", f"must be [xmin, ymin, xmax, ymax] with min < max, got {list(bounds)}")
    polygons = [list(poly) for poly in table.polygons]
    for k, (x0, y0, x1, y1) in enumerate(table.boxes):
        if not (x0 < x1 and y0 < y1):
            raise w.error(f"arena.boxes[{k}]", "expected [xmin, ymin, xmax, ymax] with min < max")
        polygons.append([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    try:
        make_arena(bounds, table.circles, polygons)
    except ValueError as error:
        raise w.error("arena", str(error)) from None
    return WorldMap(bounds=bounds, circles=list(table.circles), polygons=polygons)


def _inside(w: _Where, where: str, point: tuple[float, float], world: WorldMap, margin: float) -> tuple[float, float]:
    """``point`` if it lies inside the arena's walls, ``margin`` away from them."""
    xmin, ymin, xmax, ymax = world.bounds
    x, y = point
    if not (xmin + margin <= x <= xmax - margin and ymin + margin <= y <= ymax - margin):
        raise w.error(
            where,
            f"({x:g}, {y:g}) is outside the arena {list(world.bounds)}"
            + (f" (less than the radius {margin:g} m from a wall)" if margin else ""),
            "move it inside arena.bounds, or widen the bounds",
        )
    return (x, y)


def _distance_to_polygon(x: float, y: float, vertices: Sequence[tuple[float, float]]) -> float:
    """Distance from (x, y) to a polygon's area: 0 inside, else to its nearest edge."""
    inside = False
    nearest = math.inf
    for (x0, y0), (x1, y1) in zip(vertices, [*vertices[1:], vertices[0]], strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
        dx, dy = x1 - x0, y1 - y0
        length2 = dx * dx + dy * dy
        u = 0.0 if length2 == 0 else min(1.0, max(0.0, ((x - x0) * dx + (y - y0) * dy) / length2))
        nearest = min(nearest, math.hypot(x - x0 - u * dx, y - y0 - u * dy))
    return 0.0 if inside else nearest


def _free(w: _Where, robots: Sequence[RobotSpec], world: WorldMap) -> None:
    """Every start pose in the free arena: inside the walls, clear of obstacles and of each other."""
    for r in robots:
        where = f"team.start[{r.id}]"
        _inside(w, where, (r.x, r.y), world, r.radius)
        for k, (cx, cy, cr) in enumerate(world.circles):
            if math.hypot(r.x - cx, r.y - cy) < cr + r.radius:
                raise w.error(
                    where,
                    f"robot {r.id} at ({r.x:g}, {r.y:g}) overlaps arena.circles[{k}]",
                    "move the start or the obstacle",
                )
        for k, poly in enumerate(world.polygons):
            if _distance_to_polygon(r.x, r.y, poly) < r.radius:
                raise w.error(
                    where,
                    f"robot {r.id} at ({r.x:g}, {r.y:g}) overlaps obstacle polygon {k} "
                    "(arena.polygons, then arena.boxes)",
                    "move the start or the obstacle",
                )
    _apart(
        w,
        "team.start",
        [(r.x, r.y) for r in robots],
        [r.radius for r in robots],
        "robots {i} and {j} start {gap:.3f} m apart (centre to centre); bodies of radius "
        "{radius:g} m need at least {need:.3f} m",
        "space the start poses further apart",
    )


def _apart(
    w: _Where, where: str, points: Sequence[tuple[float, float]], radii: Sequence[float], problem: str, fix: str
) -> None:
    """Every two points at least the sum of their radii apart (no two bodies overlap)."""
    order = sorted(range(len(points)), key=lambda k: points[k][0])
    widest = 2 * max(radii, default=0.0)
    for a, i in enumerate(order):  # sweep along x: only neighbours within 2 R can overlap
        for j in itertools.islice(order, a + 1, None):
            if points[j][0] - points[i][0] >= widest:
                break
            gap = math.hypot(points[i][0] - points[j][0], points[i][1] - points[j][1])
            need = radii[i] + radii[j]
            if gap < need - 1e-9:
                raise w.error(where, problem.format(i=min(i, j), j=max(i, j), gap=gap, need=need, radius=radii[i]), fix)


def _relations(
    w: _Where, where: str, phase: PhaseTable, count: int, radius: float
) -> tuple[str, tuple[Relation, ...]] | None:
    d = phase.d
    if phase.relations is not None:
        rels = []
        for k, table in enumerate(phase.relations):
            if (table.kind is None) != (table.leader is None):
                raise w.error(
                    f"{where}.relations[{k}]", "a follower needs both `leader` and `kind`; the team leader has neither"
                )
            rels.append(
                Relation(
                    robot=table.robot,
                    leader=table.leader,
                    kind=table.kind,
                    d=table.d if table.d is not None else d,
                    theta=math.radians(table.theta_deg),
                    side=table.side,
                )
            )
        return phase.formation or "custom", tuple(sorted(rels, key=lambda r: r.robot))
    if phase.formation is None:
        return None
    name = phase.formation
    if name not in CATALOGUE:
        raise w.error(f"{where}.formation", f"unknown formation {name!r}", suggest(name, CATALOGUE))
    kwargs: dict[str, Any] = {}
    if phase.side is not None:
        kwargs["side"] = phase.side
    if phase.theta_deg is not None:
        kwargs["theta"] = math.radians(phase.theta_deg)
    if phase.order is not None:
        kwargs["order"] = phase.order
    try:
        return name, tuple(CATALOGUE[name](count, d, radius, **kwargs))
    except (TypeError, ValueError) as error:
        raise w.error(where, str(error)) from None


def _phases(
    w: _Where,
    tables: Sequence[PhaseTable],
    count: int,
    radius: float,
    world: WorldMap,
    duration_s: float,
    cut: bool,
) -> tuple[Phase, ...]:
    phases: list[Phase] = []
    radii = {i: radius for i in range(count)}
    for k, table in enumerate(tables):
        where = f"phase[{k}]"
        at_s = table.at_s
        if k == 0 and at_s != 0:
            raise w.error(f"{where}.at_s", f"the first phase must start at 0, got {at_s}")
        if phases and at_s <= phases[-1].at_s:
            raise w.error(f"{where}.at_s", "phases must be in increasing order of at_s")
        if at_s >= duration_s:
            if cut and phases:  # the run was shortened on the command line: the rest falls after it
                break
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
        _apart(
            w,
            where,
            place(chosen[1], (0.0, 0.0, 0.0), radius),
            [radius] * count,
            "robots {i} and {j} have desired places {gap:.3f} m apart (centre to centre); "
            "bodies of radius {radius:g} m need at least {need:.3f} m",
            "change the relations (e.g. the sides of a line chain) or the gap d",
        )
        tgt = _inside(w, f"{where}.target", table.target, world, 0.0) if table.target else None
        phases.append(
            Phase(
                at_s=at_s,
                formation=chosen[0],
                relations=chosen[1],
                target=tgt,
                converge_within_s=table.converge_within_s,
                hold_s=table.hold_s,
                tolerance=table.tolerance,
                judged=table.judged,
            )
        )
    return tuple(phases)


def _start(w: _Where, team: TeamTable) -> tuple[RobotSpec, ...]:
    count, radius = team.count, team.radius
    if team.start is not None:
        if len(team.start) != count:
            raise w.error(
                "team.start",
                f"lists {len(team.start)} poses for {count} robots",
                "give one [x, y, heading_deg] per robot",
            )
        return tuple(
            RobotSpec(id=i, radius=radius, x=x, y=y, phi=math.radians(h)) for i, (x, y, h) in enumerate(team.start)
        )
    if team.start_formation is None:
        raise w.error(
            "team.start",
            "missing",
            "give `start = [[x, y, heading_deg], ...]` or "
            '`start_formation = "line"` with `start_pose = [x, y, heading_deg]`',
        )
    x0, y0, h0 = team.start_pose
    name, d = team.start_formation, team.start_d
    if name not in CATALOGUE:
        raise w.error("team.start_formation", f"unknown formation {name!r}", suggest(name, CATALOGUE))
    try:
        if name == "column" and team.start_order is not None:
            rels = make_column(count, d, radius, team.start_order)
        elif name in ("line", "square") and team.start_side is not None:
            rels = CATALOGUE[name](count, d, radius, side=team.start_side)
        else:
            rels = CATALOGUE[name](count, d, radius)
    except (TypeError, ValueError) as error:
        raise w.error("team.start_formation", str(error)) from None
    return tuple(
        RobotSpec(id=i, radius=radius, x=p[0], y=p[1], phi=math.radians(h0))
        for i, p in enumerate(place(rels, (x0, y0, math.radians(h0)), radius))
    )


def place(
    relations: tuple[Relation, ...] | list[Relation],
    leader_pose: tuple[float, float, float],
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
