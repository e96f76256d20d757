"""``formations atlas``: families of generated cases, run in parallel in-process.

The cases run on local worker processes or on a Dask cluster (deploy/cluster.py).

Each case is a scenario written as TOML from (atlas seed, family, index) and
run with deploy.runner.run_scenario, corrected and, with ``compare``, under
--paper-literal.  The deadline of every phase comes from its geometry
(``deadline_s``, docs/atlas.md), never from the case.  Results go to a CSV, a
markdown table per family, the TOML of every failing case, and two pictures.
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from agents.formations import CATALOGUE, validate_team
from deploy.cluster import ClusterError, PointError, run_points
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import Scenario, parse_scenario, place
from protocol.faults import FaultRule
from protocol.messages import Relation

FAMILIES = ("free", "switch", "turn", "stars", "obstacles")
"""free: one formation from random poses; switch: from one formation to another;
turn: the target moves, the team turns; stars: the shapes with a robot inside
(diamond, both stars, hexagon) from a line start; obstacles: free among a random
band of circles, crossed, and the formation held past it."""

SMALLEST_TEAM = {"line": 3, "column": 3, "square": 4, "diamond": 4, "star-a": 4, "star-b": 4, "hexagon": 6}
RADIUS = 0.1
V_CRUISE, V_MAX = 0.2, 0.3
BASE_S, SLACK, PER_LEVEL_S = 20.0, 1.5, 2.0
FIELD_M = 10.0
"""obstacles: how far the band of obstacles reaches beyond the start box (m)."""


@dataclass(frozen=True)
class Case:
    family: str
    index: int
    seed: int
    formation: str
    team: int
    d: float
    obstacles: int
    deadline_s: float
    text: str

    @property
    def name(self) -> str:
        return f"atlas-{self.family}-{self.index:03d}"


@dataclass(frozen=True)
class Outcome:
    family: str
    case: str
    seed: int
    variant: str
    formation: str
    team: int
    d: float
    obstacles: int
    deadline_s: float
    converged: bool
    settling_s: float
    """The latest settling time over the phases, from each phase's start (NaN if one never settled)."""
    final_error_m: float
    collisions: int
    min_separation_m: float
    wall_s: float


def tree_depth(relations: Sequence[Relation]) -> int:
    """The longest chain of leaders from a follower up to robot 0."""
    by_robot = {r.robot: r for r in relations}

    def depth(robot: int) -> int:
        leader = by_robot[robot].leader
        return 0 if leader is None else 1 + depth(leader)

    return max(depth(r.robot) for r in relations)


def deadline_s(offsets: Sequence[float], relations: Sequence[Relation]) -> float:
    """The geometric deadline of a phase (docs/atlas.md).

    T = 20 s + 1.5 e_0 / (v_max - v_cruise) + 2 s x depth: e_0 the largest
    distance of a follower from its place when the phase starts, closed at the
    spare speed v_max - v_cruise with 50 % slack, plus 2 s per level of the
    leader tree (a follower's place settles only once its leader's has).
    """
    e0 = max(offsets, default=0.0)
    return round(BASE_S + SLACK * e0 / (V_MAX - V_CRUISE) + PER_LEVEL_S * tree_depth(relations), 1)


def _places(relations: Sequence[Relation], x0: float, y0: float, phi0: float) -> np.ndarray:
    return np.asarray(place(list(relations), (x0, y0, phi0), RADIUS))


def _random_starts(rng: np.random.Generator, n: int, box: float) -> np.ndarray:
    """n poses in a box x box square centred at the origin, no two closer than 2R + 0.1 m."""
    poses: list[tuple[float, float, float]] = []
    while len(poses) < n:
        x, y = rng.uniform(-box / 2, box / 2, 2)
        if all(math.hypot(x - p[0], y - p[1]) >= 2 * RADIUS + 0.1 for p in poses):
            poses.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return np.asarray(poses)


def _circles(
    rng: np.random.Generator, region: tuple[float, float, float, float], density: float, keep_clear: np.ndarray
) -> list[tuple[float, float, float]]:
    """Circles of radius 0.1-0.3 m covering ``density`` of ``region``, clear of the starts."""
    xmin, ymin, xmax, ymax = region
    area = density * (xmax - xmin) * (ymax - ymin)
    circles: list[tuple[float, float, float]] = []
    covered = 0.0
    while covered < area:
        r = float(rng.uniform(0.1, 0.3))
        x, y = float(rng.uniform(xmin, xmax)), float(rng.uniform(ymin, ymax))
        if np.min(np.hypot(keep_clear[:, 0] - x, keep_clear[:, 1] - y)) < r + RADIUS + 0.3:
            continue
        if any(math.hypot(x - c[0], y - c[1]) < r + c[2] + 2 * RADIUS + 0.1 for c in circles):
            continue  # a robot fits between any two
        circles.append((round(x, 3), round(y, 3), round(r, 3)))
        covered += math.pi * r * r
    return circles


def _formation(rng: np.random.Generator, names: Sequence[str], max_team: int) -> tuple[str, int, float, list[Relation]]:
    """A formation, a team size and a gap d whose geometry the scenario format accepts
    (star-b's obliques need d of about 0.45 m or more: smaller gaps are drawn again)."""
    while True:
        d = round(float(rng.uniform(0.3, 1.0)), 3)
        name = str(rng.choice([f for f in names if SMALLEST_TEAM[f] <= max_team]))
        n = int(rng.integers(SMALLEST_TEAM[name], max_team + 1))
        relations = CATALOGUE[name](n, d, RADIUS)
        try:
            validate_team(relations, dict.fromkeys(range(n), RADIUS))
        except ValueError:
            continue
        return name, n, d, relations


def _valid(relations: Sequence[Relation]) -> bool:
    try:
        validate_team(relations, {r.robot: RADIUS for r in relations})
    except ValueError:
        return False
    return True


def _phase(
    at_s: float,
    deadline: float,
    formation: str | None = None,
    d: float | None = None,
    target: tuple[float, float] | None = None,
) -> str:
    lines = ["[[phase]]", f"at_s = {at_s:g}"]
    if formation is not None:
        lines += [f'formation = "{formation}"', f"d = {d:.3f}"]
    if target is not None:
        lines.append(f"target = [{target[0]:.2f}, {target[1]:.2f}]")
    lines.append(f"converge_within_s = {deadline:g}")
    return "\n".join(lines)


def crossing_s(x0: float, places: np.ndarray, field_end: float) -> float:
    """The time the formation laid from robot 0 at x0 takes, at v_cruise, until its last
    place has passed x = field_end (docs/atlas.md, the obstacles family's deadline)."""
    behind = x0 - float(places[:, 0].min())
    return (field_end - x0 + behind) / V_CRUISE


def make_case(
    family: str,
    index: int,
    atlas_seed: int,
    box: float = 4.0,
    density: float = 0.03,
    max_team: int = 16,
    field: float = FIELD_M,
) -> Case:
    """One case of a family, drawn from (atlas_seed, family, index) alone."""
    rng = np.random.default_rng([atlas_seed, FAMILIES.index(family), index])
    seed = int(rng.integers(1, 2**31 - 1))
    names = list(CATALOGUE) if family != "stars" else ["diamond", "star-a", "star-b", "hexagon"]
    formation, n, d, relations = _formation(rng, names, max_team)
    team_toml: list[str]
    phases: list[str] = []
    circles: list[tuple[float, float, float]] = []
    label = formation
    if family in ("free", "turn", "obstacles"):
        starts = _random_starts(rng, n, box)
        places = _places(relations, starts[0, 0], starts[0, 1], 0.0)
        first = deadline_s(list(np.hypot(*(places - starts[:, :2]).T)[1:]), relations)
        if family == "obstacles":
            # a band of obstacles from the start box to `field` beyond it: the team forms
            # among them, crosses, and holds its formation past the band
            field_end = box / 2 + field
            circles = _circles(rng, (-box / 2, -box / 2 - 2, field_end, box / 2 + 2), density, starts)
            first = round(first + crossing_s(float(starts[0, 0]), places, field_end), 1)
        team_toml = ["start = [" + ", ".join(f"[{x:.3f}, {y:.3f}, {math.degrees(h):.1f}]" for x, y, h in starts) + "]"]
        phases.append(_phase(0, first, formation, d))
        last_start, last = 0.0, first
        extent = np.vstack([starts[:, :2], places])
        if family == "turn":
            turn = float(rng.uniform(math.pi / 3, math.pi)) * float(rng.choice([-1, 1]))
            at = first + 5.0
            x_at = starts[0, 0] + V_CRUISE * at
            target = (x_at + 30 * math.cos(turn), 30 * math.sin(turn))
            local = _places(relations, 0.0, 0.0, 0.0)
            rotated = _places(relations, 0.0, 0.0, turn)
            last = deadline_s(list(np.hypot(*(local - rotated).T)), relations)
            phases.append(_phase(round(at, 1), last, target=target))
            # the arena holds the turned target, with the team's length to spare behind it
            behind = 2.0 * RADIUS + n * (d + 2.0 * RADIUS)
            extent = np.vstack([extent, [[target[0] - behind, target[1]]]])
            label = f"{formation} turn {math.degrees(turn):+.0f}"
            last_start = round(at, 1)
    else:  # switch, stars: start in formation (a line for stars), then acquire another
        start = "line" if family == "stars" else formation
        start_d = d if family == "switch" else 0.5
        start_relations = CATALOGUE[start](n, start_d, RADIUS)
        team_toml = [f'start_formation = "{start}"', "start_pose = [0.0, 0.0, 0.0]", f"start_d = {start_d:.3f}"]
        if family == "stars":
            to, new_relations = formation, relations
            at = 0.0
        else:
            others = [
                f for f in CATALOGUE if f != formation and SMALLEST_TEAM[f] <= n and _valid(CATALOGUE[f](n, d, RADIUS))
            ]
            to = str(rng.choice(others))
            new_relations = CATALOGUE[to](n, d, RADIUS)
            phases.append(_phase(0, 15.0, formation, d))
            at = 20.0
            label = f"{formation} -> {to}"
        old, new = _places(start_relations, 0, 0, 0), _places(new_relations, 0, 0, 0)
        offsets = np.hypot(*(old - new).T)
        extent = np.vstack([old, new])
        last = deadline_s(list(offsets), new_relations)
        phases.append(_phase(at, last, to, d))
        last_start = at
    duration = round(last_start + last + 10.0, 1)
    x_target = round(V_CRUISE * duration + box + 10.0, 1)
    turn_targets = [ln for ln in phases if "target" in ln]
    reach = max(x_target, 40.0) + 5.0
    side = 40.0 if turn_targets else 8.0  # the walls: 5 m behind, 8 m (turns: 40 m) beside
    low, high = np.minimum(extent.min(axis=0), -box / 2), np.maximum(extent.max(axis=0), box / 2)
    bounds = [float(low[0]) - 5.0, float(low[1]) - side, reach, float(high[1]) + side]
    arena = [f"bounds = [{', '.join(f'{b:.1f}' for b in bounds)}]"]
    if circles:
        arena.append("circles = [" + ", ".join(f"[{x}, {y}, {r}]" for x, y, r in circles) + "]")
    text = "\n".join(
        [
            f"# atlas family {family}, case {index}, atlas seed {atlas_seed}: {label}, {n} robots, d = {d} m",
            "[scenario]",
            f'name = "atlas-{family}-{index:03d}"',
            f"duration_s = {duration:g}",
            f"seed = {seed}",
            "[team]",
            f"count = {n}",
            f"radius = {RADIUS}",
            *team_toml,
            "[arena]",
            *arena,
            "[target]",
            f"at = [{x_target}, 0.0]",
            *phases,
            "",
        ]
    )
    return Case(family, index, seed, label, n, d, len(circles), last, text)


def run_case(
    case: Case, variant: str, faults: tuple[FaultRule, ...] = (), compensate: bool = False, out: Path | None = None
) -> Outcome:
    """Run one case (in a worker process) through deploy.runner.run_scenario."""
    scenario = parse_scenario(case.text)
    scenario = replace(scenario, faults=scenario.faults + faults)
    literal = variant == "literal"
    params = scenario_params(scenario, literal, {"compensate_latency": compensate} if compensate else {})
    summary = run_scenario(scenario, params, out=out, record=out is not None, paper_literal=literal).summary
    phases = [p for p in summary["phases"] if p.get("counts", True)]
    settled = [p["settling_s"] for p in phases]
    return Outcome(
        case.family,
        case.name,
        case.seed,
        variant,
        case.formation,
        case.team,
        case.d,
        case.obstacles,
        case.deadline_s,
        bool(summary["converged"]),
        math.nan if any(s is None for s in settled) else max(settled),
        float(phases[-1]["final_error_m"]),
        int(summary["collisions"]),
        float(summary["min_separation_m"] if summary["min_separation_m"] is not None else math.inf),
        float(summary["wall_s"]),
    )


def make_atlas(
    families: Sequence[str],
    cases: int,
    atlas_seed: int,
    box: float = 4.0,
    density: float = 0.03,
    max_team: int = 16,
    field: float = FIELD_M,
) -> list[Case]:
    """``cases`` cases of every family; the same arguments give the same atlas anywhere."""
    return [make_case(f, i, atlas_seed, box, density, max_team, field) for f in families for i in range(cases)]


def run_atlas(
    atlas: Sequence[Case],
    variants: Sequence[str],
    jobs: int = 2,
    faults: tuple[FaultRule, ...] = (),
    compensate: bool = False,
    quiet: bool = False,
    partial: Path | None = None,
    cluster: str | None = None,
) -> list[Outcome]:
    """Run every case under every variant in ``jobs`` worker processes or on ``cluster``
    (deploy/cluster.py), with progress; each outcome is appended to the CSV ``partial`` as
    it arrives (an interrupted atlas keeps what it ran)."""
    todo = [(c, v) for c in atlas for v in variants]
    outcomes: list[Outcome] = []
    started = time.perf_counter()
    failed = 0
    stream = None
    if partial is not None:
        partial.parent.mkdir(parents=True, exist_ok=True)
        stream = open(partial, "w", newline="")  # noqa: SIM115 (closed below)
        writer = csv.DictWriter(stream, fieldnames=[f for f in Outcome.__dataclass_fields__])
        writer.writeheader()
    calls = [(c, v, faults, compensate) for c, v in todo]
    try:
        for done, (_, outcome) in enumerate(run_points(run_case, calls, cluster, jobs), 1):
            outcomes.append(outcome)
            if stream is not None:
                writer.writerow(asdict(outcome))
                stream.flush()
            failed += not outcome.converged or outcome.collisions > 0
            if not quiet:
                elapsed = time.perf_counter() - started
                eta = elapsed / done * (len(todo) - done)
                print(
                    f"\r  {done}/{len(todo)} runs, {failed} failed  ({elapsed:.0f} s, ~{eta:.0f} s left)",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
    except PointError as error:
        case, variant = todo[error.index]
        raise RuntimeError(f"atlas case {case.name} ({variant}) raised {error.__cause__!r}") from error.__cause__
    finally:
        if stream is not None:
            stream.close()
    if not quiet:
        print(file=sys.stderr)
    outcomes.sort(key=lambda o: (FAMILIES.index(o.family), o.case, o.variant))
    return outcomes


def _p(values: Sequence[float], q: float) -> str:
    return "-" if not values else f"{float(np.percentile(values, q)):.1f}"


def family_rows(outcomes: Sequence[Outcome]) -> list[dict[str, Any]]:
    """One row per (family, variant): the figures of the markdown table."""
    rows = []
    for family in FAMILIES:
        for variant in ("corrected", "literal"):
            group = [o for o in outcomes if o.family == family and o.variant == variant]
            if not group:
                continue
            settled = [o.settling_s for o in group if not math.isnan(o.settling_s)]
            rows.append(
                {
                    "family": family,
                    "variant": variant,
                    "cases": len(group),
                    "converged": sum(o.converged for o in group) / len(group),
                    "settling_median_s": _p(settled, 50),
                    "settling_p95_s": _p(settled, 95),
                    "final_error_median_m": f"{float(np.median([o.final_error_m for o in group])):.3f}",
                    "contacts": sum(o.collisions for o in group),
                    "cases_with_contact": sum(o.collisions > 0 for o in group),
                    "smallest_separation_m": f"{min(o.min_separation_m for o in group):.3f}",
                }
            )
    return rows


def render_markdown(outcomes: Sequence[Outcome], header: str) -> str:
    lines = [
        header,
        "",
        "| family | variant | cases | converged on time | settling median (s) | settling p95 (s) "
        "| final error median (m) | contacts (cases) | smallest separation (m) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in family_rows(outcomes):
        lines.append(
            f"| {r['family']} | {r['variant']} | {r['cases']} | {r['converged']:.1%} "
            f"| {r['settling_median_s']} | {r['settling_p95_s']} | {r['final_error_median_m']} "
            f"| {r['contacts']} ({r['cases_with_contact']}) | {r['smallest_separation_m']} |"
        )
    failing = [o for o in outcomes if o.variant == "corrected" and (not o.converged or o.collisions)]
    lines += ["", f"Failing corrected cases ({len(failing)}):", ""]
    lines += [
        f"- `{o.case}` seed {o.seed}: {o.formation}, {o.team} robots, d = {o.d} m, "
        f"{'settled ' + format(o.settling_s, '.1f') + ' s' if not math.isnan(o.settling_s) else 'never settled'}"
        f" (deadline {o.deadline_s:g} s), final error {o.final_error_m:.3f} m, "
        f"contacts {o.collisions}"
        for o in failing
    ]
    return "\n".join(lines) + "\n"


def worst(outcomes: Sequence[Outcome], family: str, k: int) -> list[Outcome]:
    """The k worst corrected cases of a family: contacts, then not converged, then error."""
    group = [o for o in outcomes if o.family == family and o.variant == "corrected"]
    return sorted(group, key=lambda o: (-o.collisions, o.converged, -o.final_error_m))[:k]


def plot_snapshots(atlas: Sequence[Case], outcomes: Sequence[Outcome], out_dir: Path, k: int = 4) -> Path:
    """A grid: per family (rows) the final poses of its k worst corrected cases, re-run recorded."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    from recording.reader import read_recording

    by_name = {c.name: c for c in atlas}
    families = [f for f in FAMILIES if any(o.family == f for o in outcomes)]
    figure = Figure(figsize=(3.2 * k, 3.0 * len(families)), layout="constrained")
    axes = np.atleast_2d(figure.subplots(len(families), k, squeeze=False))
    (out_dir / "worst").mkdir(parents=True, exist_ok=True)
    for row, family in enumerate(families):
        picked = worst(outcomes, family, k)
        for col in range(k):
            ax = axes[row, col]
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
            if col >= len(picked):
                ax.axis("off")
                continue
            o = picked[col]
            case = by_name[o.case]
            mcap = out_dir / "worst" / f"{case.name}.mcap"
            run_case(case, "corrected", out=mcap)
            poses = read_recording(mcap).poses()[-1]
            scenario: Scenario = parse_scenario(case.text)
            cx, cy = poses[:, 0].mean(), poses[:, 1].mean()
            span = max(1.5, float(np.ptp(poses[:, :2], axis=0).max()) / 2 + 0.6)
            for circle in scenario.world.circles:
                ax.add_patch(Circle((circle[0], circle[1]), circle[2], color="0.6"))
            for i, (x, y, phi) in enumerate(poses):
                ax.add_patch(Circle((x, y), RADIUS, color="C3" if i == 0 else "C0", alpha=0.8))
                ax.plot([x, x + 0.2 * math.cos(phi)], [y, y + 0.2 * math.sin(phi)], "k-", lw=0.6)
                ax.text(x, y, str(i), fontsize=5, ha="center", va="center", color="white")
            ax.set_xlim(cx - span, cx + span)
            ax.set_ylim(cy - span, cy + span)
            mark = "contact" if o.collisions else "ok" if o.converged else "FAIL"
            ax.set_title(
                f"{case.name} seed {case.seed}\n{o.formation}, n={o.team}, d={o.d}: {mark}, e={o.final_error_m:.2f} m",
                fontsize=6,
            )
    figure.suptitle("final poses of the worst corrected cases per family (robot 0 red)")
    path = out_dir / "worst.png"
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=110)
    return path


def plot_rates(outcomes: Sequence[Outcome], out_dir: Path) -> Path:
    """Convergence rate against d (bins of 0.1 m) and against team size, per family and variant."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(12, 4.5), layout="constrained")
    ax_d, ax_n = figure.subplots(1, 2)
    edges = np.arange(0.3, 1.01, 0.1)
    for k, family in enumerate(FAMILIES):
        for variant, style in (("corrected", "-"), ("literal", ":")):
            group = [o for o in outcomes if o.family == family and o.variant == variant]
            if not group:
                continue
            ds = np.array([o.d for o in group])
            ok = np.array([o.converged and o.collisions == 0 for o in group], dtype=float)
            bins = np.clip(np.digitize(ds, edges) - 1, 0, len(edges) - 2)
            xs = [edges[b] + 0.05 for b in range(len(edges) - 1) if np.any(bins == b)]
            ys = [ok[bins == b].mean() for b in range(len(edges) - 1) if np.any(bins == b)]
            ax_d.plot(xs, ys, style, marker="o", color=f"C{k}", label=f"{family} {variant}")
            sizes = sorted({o.team for o in group})
            ns = np.array([o.team for o in group])
            ax_n.plot(
                sizes,
                [ok[ns == s].mean() for s in sizes],
                style,
                marker="o",
                color=f"C{k}",
                label=f"{family} {variant}",
            )
    ax_d.set_xlabel("gap d (m)")
    ax_n.set_xlabel("team size")
    for ax in (ax_d, ax_n):
        ax.set_ylabel("converged on time without contact (fraction)")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    ax_n.legend(fontsize=7)
    path = out_dir / "rates.png"
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=110)
    return path


def write_results(
    atlas: Sequence[Case], outcomes: Sequence[Outcome], out_dir: Path, header: str, pictures: bool = True
) -> list[Path]:
    """atlas.csv, atlas.md, failing/<case>.toml and (``pictures``) worst.png, rates.png."""
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "atlas.csv"
    with open(csv_path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(asdict(outcomes[0])))
        writer.writeheader()
        writer.writerows(asdict(o) for o in outcomes)
    md_path = out_dir / "atlas.md"
    md_path.write_text(render_markdown(outcomes, header))
    by_name = {c.name: c for c in atlas}
    failing_dir = out_dir / "failing"
    for o in outcomes:
        if o.variant == "corrected" and (not o.converged or o.collisions):
            failing_dir.mkdir(exist_ok=True)
            (failing_dir / f"{o.case}.toml").write_text(by_name[o.case].text)
    paths = [csv_path, md_path]
    if pictures:
        paths += [plot_snapshots(atlas, outcomes, out_dir), plot_rates(outcomes, out_dir)]
    return paths


def read_outcomes(path: Path) -> list[Outcome]:
    """The outcomes of an atlas.csv (complete or from an interrupted atlas)."""
    kinds = {
        "seed": int,
        "team": int,
        "obstacles": int,
        "collisions": int,
        "converged": lambda v: v == "True",
        "family": str,
        "case": str,
        "variant": str,
        "formation": str,
    }
    with open(path, newline="") as stream:
        reader = csv.DictReader(stream)
        if reader.fieldnames != list(Outcome.__dataclass_fields__):
            raise ValueError(f"its columns are {reader.fieldnames}, not an atlas's")
        return [
            Outcome(**{k: kinds.get(k, float)(v) for k, v in row.items()})  # type: ignore[operator]
            for row in reader
        ]


def main(args: Any, faults: tuple[FaultRule, ...]) -> int:
    """``formations atlas`` (deploy/cli.py parses the arguments)."""
    from datetime import datetime

    if args.table is not None:
        try:
            outcomes = read_outcomes(args.table)
        except (OSError, TypeError, ValueError) as error:
            print(f"formations atlas: {args.table}: not an atlas.csv ({error})", file=sys.stderr)
            return 2
        print(render_markdown(outcomes, f"{args.table}: {len(outcomes)} runs."))
        return 0

    unknown = [f for f in args.families if f not in FAMILIES]
    if unknown:
        print(f"formations atlas: unknown family {unknown[0]!r}; choose from {', '.join(FAMILIES)}", file=sys.stderr)
        return 2
    if not 3 <= args.max_team <= 16:
        print(f"formations atlas: --max-team {args.max_team} is outside 3..16", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"atlas-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    if args.field <= 0:
        print(f"formations atlas: --field {args.field:g} must be a length above 0 m", file=sys.stderr)
        return 2
    atlas = make_atlas(args.families, args.cases, args.seed, args.box, args.density, args.max_team, args.field)
    variants = ["corrected", "literal"] if args.compare else ["corrected"]
    try:
        outcomes = run_atlas(
            atlas,
            variants,
            args.jobs or min(2, os.cpu_count() or 1),
            faults,
            args.compensate,
            args.quiet,
            out / "atlas.csv",
            args.cluster,
        )
    except ClusterError as error:
        print(f"formations atlas: {error}", file=sys.stderr)
        return 2
    faults_text = ", ".join(f"latency {f.latency:g}, drop {f.drop:g}" for f in faults) or "none"
    header = (
        f"Atlas seed {args.seed}: {args.cases} cases per family, box {args.box:g} m, "
        f"obstacle density {args.density:g} over {args.field:g} m, teams 3-{args.max_team}; link faults: "
        f"{faults_text}{'; compensated' if args.compensate else ''}."
    )
    paths = write_results(atlas, outcomes, out, header, pictures=not args.no_pictures)
    print(render_markdown(outcomes, header))
    print(f"{len(outcomes)} runs: {out}/ ({', '.join(p.name for p in paths)})")
    return 0
