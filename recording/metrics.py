"""The measures of design.md section 7, as pure functions of a trajectory.

- phibar: each robot's heading low-passed with a 3 s time constant, the
  reference direction its followers are measured against.
- e_i(t) = |p_i - p_i*| for each follower; E(t) = max_i e_i.
- A phase has settled at t_c when every follower stays within
  tolerance * D_i of its place for ``hold_s`` (D_i = d_i + R_i + R_leader); it has
  converged when it settled, every follower is within tolerance at the phase's last
  tick, and the team applied the phase's command.
- A tick with no recorded truth (NaN poses) is never within tolerance: a gap breaks a hold,
  and a phase whose last tick has no truth has not converged (its end is unknown).
- Shape error: a configuration against another after the best rigid alignment.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from agents.formations import relation_after_losses
from protocol.geometry import wrap_angles
from protocol.messages import Relation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PhaseSpec:
    """A phase to measure: from ``start_tick`` on, these relations."""

    start_tick: int
    formation: str
    relations: tuple[Relation, ...]
    converge_within_s: float | None = None
    hold_s: float = 5.0
    tolerance: float = 0.1
    lost: tuple[int, ...] = ()
    """Robots lost (dead) during this part of a phase: not measured, their followers re-attached."""
    counts: bool = True
    """Whether the run's verdict depends on this part (a passing loss, later undone, does not)."""
    command: int = 0
    """The seq of the team command that starts this phase (0: the run's initial formation)."""


@dataclass(frozen=True)
class PhaseResult:
    formation: str
    start_s: float
    converged: bool
    settling_s: float | None
    deadline_s: float | None
    on_time: bool
    final_error_m: float
    max_error_after_settle_m: float | None
    steady_error_m: float
    """Mean team error E(t) over the phase's last 10 s (or all of it, if shorter)."""
    lost: tuple[int, ...] = ()
    counts: bool = True
    final_within_tolerance: bool = True
    """Every follower within tolerance * D_i of its place at the phase's last tick (False when
    that tick has no recorded truth)."""
    missing_ticks: int = 0
    """Ticks of the phase with no recorded truth (the summary's gaps say which)."""
    end_recorded: bool = True
    """Whether the phase's last tick has a recorded truth (False: how it ended is unknown)."""
    command_applied: bool = True
    """Every robot alive at the end applied the phase's team command (False: refused or never
    received, so the phase was never commanded: not converged, whatever the errors say)."""

    def as_dict(self) -> dict[str, object]:
        return {**self.__dict__, "lost": list(self.lost)}  # as the JSON summary has it


def reference_headings(phi: FloatArray, dt: float, tau_s: float = 3.0) -> FloatArray:
    """phibar_k = phibar_{k-1} + (1 - exp(-dt/tau)) wrap(phi_k - phibar_{k-1}), phibar_0 = phi_0."""
    alpha = 1.0 - math.exp(-dt / tau_s)
    out = np.empty_like(phi)
    out[0] = phi[0]
    for k in range(1, len(phi)):
        diff = wrap_angles(phi[k] - out[k - 1])
        # a tick with no truth (NaN) holds phibar; phibar starts at the first known heading
        out[k] = np.where(np.isnan(out[k - 1]), phi[k], out[k - 1] + alpha * np.where(np.isnan(diff), 0.0, diff))
    return out


def _team_error(errors: FloatArray) -> FloatArray:
    """E(t) = max_i e_i per tick (T,), NaN on a tick with no recorded truth."""
    known = ~np.isnan(errors)
    rows = known.any(axis=1)
    out = np.full(len(errors), np.nan)
    out[rows] = np.max(np.where(known[rows], errors[rows], -np.inf), axis=1)
    return out


def _last_known(values: FloatArray) -> float:
    known = values[~np.isnan(values)]
    return float(known[-1]) if len(known) else math.nan


def desired_positions(
    poses: FloatArray, phibar: FloatArray, relation: Relation, radius_i: float, radius_j: float
) -> FloatArray:
    """(T, 2) p_i* over time for one follower, from its leader's poses and phibar."""
    if relation.leader is None:
        raise ValueError(f"robot {relation.robot} leads the team: it has no desired position")
    j = relation.leader
    centre = relation.d + radius_i + radius_j
    h = np.stack([np.cos(phibar[:, j]), np.sin(phibar[:, j])], axis=1)
    n = np.stack([-h[:, 1], h[:, 0]], axis=1)
    p_j = poses[:, j, :2]
    if relation.kind == "line":
        offset = relation.side * centre * n
    elif relation.kind == "column":
        offset = -centre * h
    else:
        offset = centre * (math.sin(relation.theta) * n - math.cos(relation.theta) * h)
    result: FloatArray = p_j + offset
    return result


def follower_errors(
    poses: FloatArray, phibar: FloatArray, relations: Sequence[Relation], radii: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(errors (T, N) with NaN for the team leader, tolerance scale D_i (N,))."""
    T, N, _ = poses.shape
    errors = np.full((T, N), np.nan)
    scale = np.full(N, np.nan)
    for r in relations:
        if r.leader is None:
            continue
        target = desired_positions(poses, phibar, r, radii[r.robot], radii[r.leader])
        errors[:, r.robot] = np.hypot(*(poses[:, r.robot, :2] - target).T)
        scale[r.robot] = r.d + radii[r.robot] + radii[r.leader]
    return errors, scale


def measure_phase(
    spec: PhaseSpec,
    end_tick: int,
    poses: FloatArray,
    phibar: FloatArray,
    radii: FloatArray,
    dt: float,
    applied: bool = True,
) -> PhaseResult:
    """Settling time and errors of one phase, ticks [start_tick, end_tick); ``applied``: whether
    the team applied the phase's command."""
    window = slice(spec.start_tick, end_tick)
    errors, scale = follower_errors(poses[window], phibar[window], spec.relations, radii)
    followers = ~np.isnan(scale)
    recorded = ~np.isnan(poses[window, :, 0]).any(axis=1)
    unrecorded = np.all(np.isnan(poses[window, :, 0]), axis=1)  # ticks with no truth at all
    team_error = _team_error(errors) if followers.any() else np.where(recorded, 0.0, np.nan)
    within = recorded & np.all(errors[:, followers] <= spec.tolerance * scale[followers], axis=1)
    final_within = bool(len(within)) and bool(within[-1])
    hold = int(round(spec.hold_s / dt))
    settle: int | None = None
    # the first k from which `within` holds for hold + 1 consecutive ticks
    run = 0
    for k in range(len(within)):
        run = run + 1 if within[k] else 0
        if run > hold:
            settle = k - hold
            break
    start_s = spec.start_tick * dt
    settling_s = None if settle is None else settle * dt
    converged = settle is not None and final_within and applied
    steady = team_error[-max(1, int(round(10.0 / dt))) :]
    return PhaseResult(
        lost=spec.lost,
        counts=spec.counts,
        formation=spec.formation,
        start_s=round(start_s, 9),
        converged=converged,
        settling_s=settling_s,
        deadline_s=spec.converge_within_s,
        on_time=converged and (spec.converge_within_s is None or settling_s <= spec.converge_within_s),  # type: ignore[operator]
        final_error_m=_last_known(team_error),
        max_error_after_settle_m=None if settle is None else float(np.nanmax(team_error[settle:])),
        steady_error_m=float(steady[~np.isnan(steady)].mean()) if (~np.isnan(steady)).any() else math.nan,
        final_within_tolerance=final_within,
        command_applied=applied,
        missing_ticks=int(unrecorded.sum()),
        end_recorded=bool(unrecorded.size) and not bool(unrecorded[-1]),
    )


def reference_errors(phases: Sequence[PhaseSpec], poses: FloatArray, radii: FloatArray, dt: float) -> FloatArray:
    """E(t) = max_i e_i over the whole run (T,), each tick measured against its phase."""
    phibar = reference_headings(poses[:, :, 2], dt)
    out = np.zeros(len(poses))
    for k, spec in enumerate(phases):
        end = phases[k + 1].start_tick if k + 1 < len(phases) else len(poses)
        errors, _ = follower_errors(poses[spec.start_tick : end], phibar[spec.start_tick : end], spec.relations, radii)
        if not np.all(np.isnan(errors)):
            out[spec.start_tick : end] = _team_error(errors)
    return out


def phases_with_losses(
    phases: Sequence[PhaseSpec],
    alive: NDArray[np.bool_],
    dt: float,
    reattach: bool = True,
) -> list[PhaseSpec]:
    """The phases as the team lived them, given ``alive`` (T, N) from the truth.

    From each tick on which the set of dead robots changes, a phase part of its own:
    the dead are not measured and their followers are measured against the leader the
    loss policy gives them (agents.formations.relation_after_losses, the agents' own
    rule). A later part has no deadline of its own. The run's verdict takes a phase's
    first part if it lasted past the phase's deadline, a phase's last part if no robot
    is lost in it, and the run's last part (the team must end the run in formation);
    the other parts are passing (reported, not judged).
    """
    out: list[PhaseSpec] = []
    T = alive.shape[0]
    for k, spec in enumerate(phases):
        if spec.start_tick >= T:  # the trajectory ended before this phase
            break
        end = min(phases[k + 1].start_tick if k + 1 < len(phases) else T, T)
        starts = [t for t in range(spec.start_tick + 1, end) if not np.array_equal(alive[t], alive[t - 1])]
        bounds = [spec.start_tick, *starts, end]
        team = {r.robot: r for r in spec.relations}
        parts: list[PhaseSpec] = []
        for first in bounds[:-1]:
            gone = {int(i) for i in np.flatnonzero(~alive[first])}
            if not gone and first == spec.start_tick:
                parts.append(spec)
                continue
            relations = tuple(
                relation_after_losses(r, team, gone, reattach) for r in spec.relations if r.robot not in gone
            )
            relations = tuple(r if r.kind is not None else Relation(robot=r.robot) for r in relations)
            label = (
                f"{spec.formation}, {', '.join(map(str, sorted(gone)))} lost" if gone else f"{spec.formation}, all back"
            )
            parts.append(
                replace(
                    spec,
                    start_tick=first,
                    formation=label,
                    relations=relations,
                    converge_within_s=spec.converge_within_s if first == spec.start_tick else None,
                    lost=tuple(sorted(gone)),
                )
            )
        ends = [*(p.start_tick for p in parts[1:]), end]
        judged = [
            (n == 0 and (len(parts) == 1 or _outlasts_deadline(p, ends[n], dt))) or (n == len(parts) - 1 and not p.lost)
            for n, p in enumerate(parts)
        ]
        out += [replace(p, counts=spec.counts and judge) for p, judge in zip(parts, judged, strict=True)]
    if out:
        # the team must end the run in formation (unless that phase is not judged at all)
        out[-1] = replace(out[-1], counts=phases[-1].counts if phases else True)
    return out


def _outlasts_deadline(part: PhaseSpec, end_tick: int, dt: float) -> bool:
    """A phase's first part is judged on its deadline if it lasted that long."""
    return part.converge_within_s is not None and (end_tick - part.start_tick) * dt >= part.converge_within_s


def measure_phases(
    phases: Sequence[PhaseSpec],
    poses: FloatArray,
    radii: FloatArray,
    dt: float,
    alive: NDArray[np.bool_] | None = None,
    reattach: bool = True,
    applied: Sequence[int | None] | None = None,
) -> list[PhaseResult]:
    """Measures of every phase that starts before the trajectory ends (split at losses when
    ``alive`` is given). ``applied``: per robot, the seq of the last team command it applied
    (None: unknown or dead); a phase whose command some robot did not apply is not converged."""
    phibar = reference_headings(poses[:, :, 2], dt)
    if alive is not None and not alive.all():
        phases = phases_with_losses(phases, alive, dt, reattach)
    phases = [spec for spec in phases if spec.start_tick < len(poses) - 1]
    results = []
    for k, spec in enumerate(phases):
        end = phases[k + 1].start_tick if k + 1 < len(phases) else len(poses)
        done = applied is None or all(seq is None or seq >= spec.command for seq in applied)
        results.append(measure_phase(spec, end, poses, phibar, radii, dt, done))
    return results


def min_separation(poses: FloatArray, radii: FloatArray) -> float:
    """Smallest gap between any two robot bodies over the run (m)."""
    N = poses.shape[1]
    if N < 2:
        return math.inf
    i, j = np.triu_indices(N, 1)
    centre = np.hypot(poses[:, i, 0] - poses[:, j, 0], poses[:, i, 1] - poses[:, j, 1])
    gaps = centre - radii[i] - radii[j]
    known = gaps[~np.isnan(gaps)]
    return float(known.min()) if len(known) else math.inf


def count_collisions(contacts_per_tick: Sequence[Sequence[tuple[int, str, int]]]) -> int:
    """Contact episodes: a (robot, other, index) contact that was not there the tick before."""
    count = 0
    previous: set[tuple[int, str, int]] = set()
    for contacts in contacts_per_tick:
        now = set(contacts)
        count += len(now - previous)
        previous = now
    return count


def shape_error(a: FloatArray, b: FloatArray) -> float:
    """RMS distance between two (N, 2) configurations after the best rigid alignment."""
    a0 = a - a.mean(axis=0)
    b0 = b - b.mean(axis=0)
    angle = math.atan2(
        float(np.sum(a0[:, 0] * b0[:, 1] - a0[:, 1] * b0[:, 0])),
        float(np.sum(a0[:, 0] * b0[:, 0] + a0[:, 1] * b0[:, 1])),
    )
    c, s = math.cos(angle), math.sin(angle)
    rotated = a0 @ np.array([[c, s], [-s, c]])
    return float(np.sqrt(np.mean(np.sum((rotated - b0) ** 2, axis=1))))
