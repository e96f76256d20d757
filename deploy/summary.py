"""The run summary: the measures of design.md section 7, as JSON and as text."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from recording.metrics import PhaseSpec, count_collisions, measure_phases, min_separation

GAP_UNRECORDED = "no truth recorded for these ticks (the world did not publish them or the recorder missed them)"
GAP_LOST = "the world ran these ticks, but the recording has no truth for them (lost on the way to the recorder)"
GAP_ENDED_EARLY = "the run ended before its duration"
GAP_CUT_OFF = "the recording is cut off: its writer stopped before finishing the file"


@dataclass
class Timeline:
    """The truth stream laid out by tick: row k is tick k, NaN (poses) where none was recorded."""

    poses: NDArray[np.float64]
    contacts: list[list[tuple[int, str, int]]]
    alive: NDArray[np.bool_] | None
    gaps: list[dict[str, Any]]


def timeline(
    ticks: Sequence[int],
    poses: NDArray[np.float64],
    contacts: Sequence[Sequence[tuple[int, str, int]]],
    robots: int,
    dt: float,
    expected_ticks: int | None,
    finished: bool = True,
    alive: NDArray[np.bool_] | None = None,
    world_last: int | None = None,
) -> Timeline:
    """Rows by tick (a repeated tick keeps its first record) and the gaps: from, to, why.

    A run is expected to have ticks 0..expected_ticks. ``world_last`` is the last tick the
    world says it ran (its end, or its latest clock tick): every tick up to it has a row, and
    one without a truth is a gap of lost truths. Any other missing stretch inside is a gap of
    unrecorded ticks, a missing end a run that ended early (or a cut-off file).
    """
    last = max(max(ticks, default=-1), -1 if world_last is None else world_last)
    T = last + 1
    out = np.full((T, robots, 3), np.nan)
    out_contacts: list[list[tuple[int, str, int]]] = [[] for _ in range(T)]
    out_alive = np.ones((T, robots), dtype=bool) if alive is not None else None
    seen = np.zeros(T, dtype=bool)
    for row, tick in enumerate(ticks):
        if not 0 <= tick < T or seen[tick]:
            continue
        seen[tick] = True
        out[tick] = poses[row]
        out_contacts[tick] = list(contacts[row])
        if out_alive is not None and alive is not None:
            out_alive[tick] = alive[row]
    gaps: list[dict[str, Any]] = []

    def gap(first: int, end: int, why: str) -> None:
        gaps.append(
            {
                "from_tick": first,
                "to_tick": end - 1,
                "from_s": round(first * dt, 9),
                "to_s": round((end - 1) * dt, 9),
                "ticks": end - first,
                "why": why,
            }
        )

    missing = np.flatnonzero(~seen)
    if len(missing):
        runs = np.split(missing, np.flatnonzero(np.diff(missing) > 1) + 1)
        for run in runs:
            gap(int(run[0]), int(run[-1]) + 1, GAP_UNRECORDED if world_last is None else GAP_LOST)
    expected = expected_ticks if expected_ticks is not None else last
    if last < expected:
        gap(last + 1, expected + 1, GAP_ENDED_EARLY if finished else GAP_CUT_OFF)
    elif not finished:
        gaps.append(
            {
                "from_tick": last,
                "to_tick": last,
                "from_s": round(last * dt, 9),
                "to_s": round(last * dt, 9),
                "ticks": 0,
                "why": GAP_CUT_OFF,
            }
        )
    return Timeline(out, out_contacts, out_alive, gaps)


def summarize(
    poses: NDArray[np.float64],
    contacts: Sequence[Sequence[tuple[int, str, int]]],
    phases: Sequence[PhaseSpec],
    radii: Sequence[float],
    dt: float,
    alive: NDArray[np.bool_] | None = None,
    reattach: bool = True,
    gaps: Sequence[dict[str, Any]] = (),
    applied: Sequence[int | None] | None = None,
    **header: Any,
) -> dict[str, Any]:
    """The JSON summary: header fields, then completeness, collisions, separation and phases.

    ``poses`` (T, N, 3) and ``contacts`` per tick come from the truth stream, live or
    recorded (laid out by ``timeline``, with its ``gaps``), so a run and its report give
    the same figures. ``complete`` is true only with no gap; ``converged`` only for a
    complete run whose every judged phase converged on time. With ``alive`` (T, N), a phase
    is measured in parts at every loss (recording.metrics.phases_with_losses); ``applied``
    is each robot's last applied team command (recording.metrics.measure_phases).
    """
    r = np.asarray(radii, dtype=float)
    separation = min_separation(poses, r)
    results = measure_phases(phases, poses, r, dt, alive, reattach, applied)
    complete = not gaps
    return {
        **header,
        "ticks": len(poses) - 1,
        "sim_s": round((len(poses) - 1) * dt, 9),
        "complete": complete,
        "gaps": list(gaps),
        "collisions": count_collisions(contacts),
        "min_separation_m": None if math.isinf(separation) else round(separation, 6),
        "converged": complete and all(p.converged and p.on_time for p in results if p.counts),
        "phases": [_finite(p.as_dict()) for p in results],
    }


def _finite(values: dict[str, Any]) -> dict[str, Any]:
    """NaN (a phase with no recorded tick) as null, so that the JSON stays JSON."""
    return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in values.items()}


COUNTERS = ("dropped", "delayed", "duplicated", "reordered", "stale", "malformed", "leader_losses")


def link_totals(per_robot: Sequence[Any]) -> dict[str, int]:
    """Injected faults and link events summed over the robots (from each one's counters)."""
    return {name: int(sum(getattr(c, name, 0) for c in per_robot)) for name in COUNTERS}


def _m(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def gap_text(gap: dict[str, Any]) -> str:
    """One gap as the text summary names it, e.g. ``truth missing ticks 943-1531 (589 ticks, ...)``."""
    if not gap["ticks"]:
        return f"after tick {gap['to_tick']} ({gap['to_s']:.2f} s): {gap['why']}"
    what = "truth missing" if gap["why"] in (GAP_UNRECORDED, GAP_LOST) else "missing"
    span = f"{gap['from_s']:.2f}-{gap['to_s']:.2f} s"
    return f"{what} ticks {gap['from_tick']}-{gap['to_tick']} ({gap['ticks']} ticks, {span}): {gap['why']}"


def render_text(summary: dict[str, Any]) -> str:
    """A human summary of one run."""
    lines = [
        f"scenario {summary['scenario']}  mode {summary['mode']}"
        + (f" ({summary['topology']})" if summary.get("topology") else "")
        + f"  seed {summary['seed']}",
        f"  {summary['ticks']} ticks ({summary['sim_s']:.1f} s sim) in {summary['wall_s']:.2f} s wall"
        f"  ({summary['ticks'] / max(summary['wall_s'], 1e-9):,.0f} ticks/s)",
        f"  collisions {summary['collisions']}  min separation {_m(summary['min_separation_m'])} m",
        "  phase              start   settled   deadline   final err   max err after",
    ]
    for p in summary["phases"]:
        settled = "never" if p["settling_s"] is None else f"{p['settling_s']:.1f} s"
        deadline = "-" if p["deadline_s"] is None else f"{p['deadline_s']:.0f} s"
        mark = "ok" if p["converged"] and p["on_time"] else "LATE" if p["converged"] else "FAIL"
        if not p.get("end_recorded", True):
            mark = "UNKNOWN (its last tick has no truth)"
        elif not p.get("command_applied", True):
            mark += " (command not applied)"
        elif p["settling_s"] is not None and not p.get("final_within_tolerance", True):
            mark += " (left tolerance)"
        if p.get("missing_ticks"):
            mark += f" ({p['missing_ticks']} tick{'s' if p['missing_ticks'] > 1 else ''} without truth)"
        if not p.get("counts", True):
            mark += " (passing)"
        lines.append(
            f"  {p['formation']:<16} {p['start_s']:6.1f} s  {settled:>8}  {deadline:>8}"
            f"  {_m(p['final_error_m']):>8} m  {_m(p['max_error_after_settle_m']):>8} m  {mark}"
        )
    links = summary.get("links")
    if links and any(links.values()):
        lines.append("  links: " + ", ".join(f"{k} {v}" for k, v in links.items() if v))
    if "out" in summary:
        lines.append(f"  recording: {summary['out']}")
    for gap in summary.get("gaps", []):
        lines.append(f"  INCOMPLETE: {gap_text(gap)}")
    if any(not p.get("counts", True) for p in summary["phases"]):
        lines.append(
            "  (passing: not judged: a phase the scenario marks `judged = false`, or a part of "
            "a phase that a later loss or return ended)"
        )
    if not summary.get("complete", True):
        lines.append("complete: NO (the verdict cannot be yes)")
    lines.append("converged: " + ("yes, every phase on time" if summary["converged"] else "NO"))
    return "\n".join(lines)
