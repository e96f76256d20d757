"""The run summary: the measures of design.md section 7, as JSON and as text."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from recording.metrics import PhaseSpec, count_collisions, measure_phases, min_separation


def summarize(
    poses: NDArray[np.float64], contacts: Sequence[Sequence[tuple[int, str, int]]],
    phases: Sequence[PhaseSpec], radii: Sequence[float], dt: float,
    alive: NDArray[np.bool_] | None = None, reattach: bool = True, **header: Any,
) -> dict[str, Any]:
    """The JSON summary: header fields, then collisions, separation and per-phase measures.

    ``poses`` (T, N, 3) and ``contacts`` per tick come from the truth stream,
    live or recorded, so a run and its report give the same figures. With ``alive``
    (T, N), a phase is measured in parts at every loss (recording.metrics.phases_with_losses).
    """
    r = np.asarray(radii, dtype=float)
    separation = min_separation(poses, r)
    results = measure_phases(phases, poses, r, dt, alive, reattach)
    return {
        **header,
        "ticks": len(poses) - 1,
        "sim_s": round((len(poses) - 1) * dt, 9),
        "collisions": count_collisions(contacts),
        "min_separation_m": None if math.isinf(separation) else round(separation, 6),
        "converged": all(p.converged and p.on_time for p in results if p.counts),
        "phases": [p.as_dict() for p in results],
    }


COUNTERS = ("dropped", "delayed", "duplicated", "reordered", "stale", "malformed", "leader_losses")


def link_totals(per_robot: Sequence[Any]) -> dict[str, int]:
    """Injected faults and link events summed over the robots (from each one's counters)."""
    return {name: int(sum(getattr(c, name, 0) for c in per_robot)) for name in COUNTERS}


def _m(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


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
    if any(not p.get("counts", True) for p in summary["phases"]):
        lines.append("  (passing: a part of a phase that a later loss or return ended; not judged)")
    lines.append("converged: " + ("yes, every phase on time" if summary["converged"] else "NO"))
    return "\n".join(lines)
