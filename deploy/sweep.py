"""``formations sweep``: a grid of fault levels x seeds x compensation, run in parallel.

Each point of the grid is one lockstep run, in-process or with one OS process
per robot (deterministic: the same point gives the same result anywhere),
recorded to its own MCAP; the points run on local worker processes or on a
Dask cluster (deploy/cluster.py); the results go to a CSV and to PNG plots of
settling time, steady-state error, collisions and message statistics against
the fault level.
"""

from __future__ import annotations

import csv
import itertools
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from deploy.cluster import PointError, parse_local, run_points
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from deploy.supervisor import run_distributed
from protocol.faults import FaultRule


@dataclass(frozen=True)
class Point:
    latency: float
    drop: float
    seed: int
    compensate: bool


@dataclass(frozen=True)
class Outcome:
    latency: float
    drop: float
    seed: int
    compensate: bool
    converged: bool
    phases_on_time: int
    phases: int
    settling_s: float
    """Mean settling time over the phases that settled (NaN if none did)."""
    steady_error_m: float
    """Mean over phases of the team error over each phase's last 10 s."""
    final_error_m: float
    collisions: int
    min_separation_m: float
    dropped: int
    delayed: int
    stale: int
    leader_losses: int
    mcap: str


MODES = ("inprocess", "lockstep")
"""inprocess: the whole team in the worker's process; lockstep: one OS process per robot."""


def run_point(scenario_name: str, point: Point, out_dir: str, mode: str = "inprocess") -> Outcome:
    """One run of the grid (in a worker process), in ``mode`` (MODES)."""
    scenario = load_scenario(scenario_name)
    faults = (FaultRule(drop=point.drop, latency=point.latency),) if (point.drop or point.latency) else ()
    scenario = replace(scenario, seed=point.seed, faults=scenario.faults + faults)
    params = scenario_params(scenario, overrides={"compensate_latency": point.compensate})
    out = Path(out_dir) / (
        f"{scenario.name}-lat{point.latency:g}-drop{point.drop:g}-"
        f"seed{point.seed}-{'comp' if point.compensate else 'raw'}.mcap"
    )
    if mode == "inprocess":
        summary = run_scenario(scenario, params, out=out).summary
    else:
        # the sweep's progress line is its report: the supervisor's per-process lines stay out
        summary = run_distributed(scenario, params, mode=mode, out=out, announce=lambda text: None).summary
    phases = summary["phases"]
    settled = [p["settling_s"] for p in phases if p["settling_s"] is not None]
    steady = [p["steady_error_m"] for p in phases]
    links = summary["links"]
    return Outcome(
        point.latency,
        point.drop,
        point.seed,
        point.compensate,
        bool(summary["converged"]),
        sum(bool(p["converged"] and p["on_time"]) for p in phases),
        len(phases),
        sum(settled) / len(settled) if settled else math.nan,
        sum(steady) / len(steady),
        phases[-1]["final_error_m"],
        summary["collisions"],
        summary["min_separation_m"] or 0.0,
        links["dropped"],
        links["delayed"],
        links["stale"],
        links["leader_losses"],
        str(out),
    )


def grid(latencies: Sequence[float], drops: Sequence[float], seeds: int, compensation: Sequence[bool]) -> list[Point]:
    return [
        Point(lat, drop, seed, comp)
        for comp, lat, drop, seed in itertools.product(compensation, latencies, drops, range(1, seeds + 1))
    ]


def sweep(
    scenario_name: str,
    latencies: Sequence[float],
    drops: Sequence[float],
    seeds: int,
    compensation: Sequence[bool],
    out_dir: Path,
    jobs: int | None = None,
    quiet: bool = False,
    cluster: str | None = None,
    mode: str = "inprocess",
) -> tuple[list[Outcome], Path, list[Path]]:
    """Run the grid on ``jobs`` local processes or on ``cluster`` (deploy/cluster.py);
    write the CSV and the plots; return (outcomes, csv path, png paths)."""
    load_scenario(scenario_name)  # fail early on a bad name
    out_dir.mkdir(parents=True, exist_ok=True)
    points = grid(latencies, drops, seeds, compensation)
    outcomes: list[Outcome] = []
    started = time.perf_counter()
    # a remote worker writes where the same absolute path is (a file system the workers share)
    remote = cluster is not None and parse_local(cluster) is None
    folder = str(out_dir.resolve() if remote else out_dir)
    name = str(Path(scenario_name).resolve()) if remote and Path(scenario_name).is_file() else scenario_name
    calls = [(name, p, folder, mode) for p in points]
    try:
        for done, (_, outcome) in enumerate(run_points(run_point, calls, cluster, jobs), 1):
            outcomes.append(outcome)
            if not quiet:
                elapsed = time.perf_counter() - started
                eta = elapsed / done * (len(points) - done)
                print(
                    f"\r  {done}/{len(points)} runs  ({elapsed:.0f} s, ~{eta:.0f} s left)",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
    except PointError as error:
        raise RuntimeError(f"sweep point {points[error.index]} raised {error.__cause__!r}") from error.__cause__
    if not quiet:
        print(file=sys.stderr)
    outcomes.sort(key=lambda o: (o.compensate, o.latency, o.drop, o.seed))
    csv_path = out_dir / "sweep.csv"
    with open(csv_path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(asdict(outcomes[0])))
        writer.writeheader()
        writer.writerows(asdict(o) for o in outcomes)
    return outcomes, csv_path, plot(outcomes, out_dir, load_scenario(scenario_name).name)


def table(outcomes: Sequence[Outcome]) -> list[dict[str, Any]]:
    """Means over seeds for every (compensate, latency, drop)."""
    rows = []
    key = lambda o: (o.compensate, o.latency, o.drop)  # noqa: E731
    for (comp, lat, drop), group in itertools.groupby(sorted(outcomes, key=key), key=key):
        g = list(group)
        settled = [o.settling_s for o in g if not math.isnan(o.settling_s)]
        rows.append(
            {
                "compensate": comp,
                "latency": lat,
                "drop": drop,
                "runs": len(g),
                "converged": sum(o.converged for o in g) / len(g),
                "settling_s": sum(settled) / len(settled) if settled else math.nan,
                "steady_error_m": sum(o.steady_error_m for o in g) / len(g),
                "collisions": sum(o.collisions for o in g) / len(g),
                "dropped": sum(o.dropped for o in g) / len(g),
                "leader_losses": sum(o.leader_losses for o in g) / len(g),
            }
        )
    return rows


def plot(outcomes: Sequence[Outcome], out_dir: Path, title: str) -> list[Path]:
    """Settling time, steady error, collisions and dropped messages against the drop rate."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = table(outcomes)
    figure = Figure(figsize=(12, 8.5), layout="constrained")
    axes = figure.subplots(2, 2)
    panels = [
        ("converged", "phases converged on time (fraction of runs)"),
        ("steady_error_m", "steady-state error: mean E(t), last 10 s of each phase (m)"),
        ("collisions", "collisions per run"),
        ("dropped", "messages dropped per run"),
    ]
    latencies = sorted({r["latency"] for r in rows})
    for ax, (field, label) in zip(axes.flat, panels, strict=True):
        for k, lat in enumerate(latencies):
            for comp in (False, True):
                series = sorted((r["drop"], r[field]) for r in rows if r["latency"] == lat and r["compensate"] == comp)
                if not series:
                    continue
                xs, ys = zip(*series, strict=True)
                ax.plot(
                    xs,
                    ys,
                    marker="o",
                    color=f"C{k}",
                    linestyle="--" if comp else "-",
                    label=f"latency {lat:g} ticks" + (", compensated" if comp else ""),
                )
        ax.set_xlabel("drop probability on every robot-to-robot link")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    figure.suptitle(f"{title}: formation keeping against link faults (mean over seeds)")
    path = out_dir / "sweep.png"
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=110)
    settle = Figure(figsize=(7, 4.5), layout="constrained")
    ax = settle.subplots()
    for k, lat in enumerate(latencies):
        for comp in (False, True):
            series = sorted(
                (r["drop"], r["settling_s"]) for r in rows if r["latency"] == lat and r["compensate"] == comp
            )
            if series:
                xs, ys = zip(*series, strict=True)
                ax.plot(
                    xs,
                    ys,
                    marker="o",
                    color=f"C{k}",
                    linestyle="--" if comp else "-",
                    label=f"latency {lat:g}" + (" comp." if comp else ""),
                )
    ax.set_xlabel("drop probability")
    ax.set_ylabel("mean settling time of settled phases (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    settle_path = out_dir / "settling.png"
    FigureCanvasAgg(settle)
    settle.savefig(settle_path, dpi=110)
    return [path, settle_path]


def render_table(outcomes: Sequence[Outcome]) -> str:
    lines = [
        f"{'comp':>5} {'latency':>7} {'drop':>5} {'runs':>4} {'on time':>7} {'settle s':>8} "
        f"{'steady m':>8} {'collis.':>7} {'dropped':>8} {'losses':>6}"
    ]
    for r in table(outcomes):
        lines.append(
            f"{'yes' if r['compensate'] else 'no':>5} {r['latency']:7g} {r['drop']:5g} {r['runs']:4d} "
            f"{r['converged']:7.0%} {r['settling_s']:8.1f} {r['steady_error_m']:8.3f} "
            f"{r['collisions']:7.1f} {r['dropped']:8.0f} {r['leader_losses']:6.1f}"
        )
    return "\n".join(lines)
