"""The result of a run as the Python API gives it: the summary, the trajectories, the error.

A ``Result`` is made from a recording (``from_recording``), so a finished run and a
recording opened later give the same object; a run measured without a recording
(``formations.run(..., record=False)``) has the same fields from its truth stream.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deploy.report import report
from protocol.messages import Relation, Truth
from recording.metrics import PhaseSpec, reference_errors
from recording.reader import Recording, read_recording
from recording.records import ArchitectureRecord, TruthRecord
from recording.truth_log import TruthLog


class Result:
    """One run: ``summary`` is ``formations run --json``'s object; the arrays are by recorded
    tick, read from the recording on first use."""

    def __init__(self, summary: dict[str, Any], recording: Path | None, streams: Callable[[], Streams]) -> None:
        self.summary = summary
        self.recording = recording
        """The MCAP file (None: a run measured without recording)."""
        self._streams = streams

    @cached_property
    def _arrays(self) -> Streams:
        return self._streams()

    @property
    def t(self) -> NDArray[np.float64]:
        """(T,) sim time of each recorded tick (s)."""
        return self._arrays.t

    @property
    def poses(self) -> NDArray[np.float64]:
        """(T, N, 3) x, y, phi of every robot, robots in id order: the scenario's team, then every
        robot added live (``add_robot``); NaN where a tick has no such robot (before it joins)."""
        return self._arrays.poses

    @property
    def alive(self) -> NDArray[np.bool_]:
        """(T, N) whether each robot's agent was alive, as the world saw it (False before a robot
        added live joins)."""
        return self._arrays.alive

    @property
    def error(self) -> NDArray[np.float64]:
        """(T,) formation error E(t) = max_i e_i (m), each tick against the formation commanded
        then (the scenario's phases, every live switch and the relation of a robot added live)."""
        return self._arrays.error

    def __repr__(self) -> str:
        return (
            f"Result(scenario={self.summary.get('scenario')!r}, complete={self.complete}, "
            f"converged={self.converged}, recording={str(self.recording) if self.recording else None!r})"
        )

    @property
    def complete(self) -> bool:
        return bool(self.summary.get("complete"))

    @property
    def converged(self) -> bool:
        return bool(self.summary.get("converged"))

    @property
    def phases(self) -> list[dict[str, Any]]:
        """The measures of every phase (formation, start_s, converged, settling_s, ...)."""
        phases: list[dict[str, Any]] = self.summary.get("phases", [])
        return phases

    @property
    def collisions(self) -> int:
        return int(self.summary.get("collisions", 0))

    @property
    def robots(self) -> int:
        return int(self.poses.shape[1])

    def dataframe(self) -> Any:
        """The trajectories as a pandas DataFrame, one row per (tick, robot): t, robot, x, y, phi,
        alive, and the team's error E at that tick. Needs pandas (``pip install pandas``)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Result.dataframe() needs pandas: pip install pandas") from None
        T, N = self.poses.shape[:2]
        return pd.DataFrame(
            {
                "t": np.repeat(self.t, N),
                "robot": np.tile(np.arange(N), T),
                "x": self.poses[:, :, 0].ravel(),
                "y": self.poses[:, :, 1].ravel(),
                "phi": self.poses[:, :, 2].ravel(),
                "alive": self.alive.ravel(),
                "error": np.repeat(self.error, N),
            }
        )


@dataclass(frozen=True)
class Streams:
    """A run's arrays, by recorded tick."""

    t: NDArray[np.float64]
    poses: NDArray[np.float64]
    alive: NDArray[np.bool_]
    error: NDArray[np.float64]


def architecture_phases(architectures: list[ArchitectureRecord], dt: float) -> list[PhaseSpec]:
    """The formations the team was commanded, each from the tick it took effect on."""
    phases: list[PhaseSpec] = []
    for record in architectures:
        relations = tuple(
            Relation(robot=r.id, leader=r.leader, kind=r.relation, d=r.d, theta=r.theta, side=1 if r.side >= 0 else -1)
            for r in record.robots
        )
        start = int(round(record.t / dt))
        if phases and phases[-1].start_tick >= start:
            phases.pop()  # two records of one tick: the later one holds
        phases.append(PhaseSpec(start_tick=start, formation=record.formation, relations=relations))
    return phases


def _team_arrays(truths: Sequence[TruthRecord | Truth], n: int) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(T, N, 3) poses and (T, N) alive of robots 0 .. N - 1 (N at least ``n``, the scenario's
    team, and every robot that joined live): NaN and False where a tick has no such robot
    (before a robot joins)."""
    n = max(n, 1 + max((r.id for t in truths for r in t.robots), default=-1))
    poses = np.full((len(truths), n, 3), np.nan)
    alive = np.zeros((len(truths), n), dtype=bool)
    for k, truth in enumerate(truths):
        for r in truth.robots:
            if r.id >= 0:
                poses[k, r.id] = (r.x, r.y, r.phi)
                alive[k, r.id] = r.alive
    return poses, alive


def team_error(recording: Recording, poses: NDArray[np.float64]) -> NDArray[np.float64]:
    """E(t) of a recording's team ``poses`` (the robots that joined live too), each tick against
    the architecture recorded for it."""
    config = recording.config
    scenario = {r.id: r.radius for r in config.robots}
    radius = next(iter(scenario.values()), 0.0)  # a robot that joins has the team's radius
    radii = np.array([scenario.get(i, radius) for i in range(poses.shape[1])])
    team = range(poses.shape[1])  # (a relation of a robot no truth has is left out)
    phases = [
        replace(p, relations=tuple(r for r in p.relations if r.robot in team and r.leader in (None, *team)))
        for p in architecture_phases(recording.architectures, config.dt)
    ]
    if not phases:
        return np.full(len(poses), np.nan)
    return reference_errors(phases, poses, radii, config.dt)


def recorded_streams(path: Path) -> Streams:
    recording = read_recording(path)
    poses, alive = _team_arrays(recording.truths, recording.robot_count)
    return Streams(
        t=np.array([truth.t for truth in recording.truths], dtype=float),
        poses=poses,
        alive=alive,
        error=team_error(recording, poses),
    )


def from_recording(path: str | Path, summary: dict[str, Any] | None = None) -> Result:
    """The result of the run recorded at ``path``; ``summary`` (a run's own) replaces the report's."""
    path = Path(path)
    if summary is None:
        summary = report(path)
    return Result(summary, path, lambda: recorded_streams(path))


def from_truth(
    summary: dict[str, Any], truth: TruthLog, phases: list[PhaseSpec], radii: list[float], dt: float
) -> Result:
    """The result of an in-process run measured without a recording, from its truth stream."""

    def streams() -> Streams:
        poses, alive = _team_arrays(truth.truths, len(radii))
        return Streams(
            t=np.array([t.t_s for t in truth.truths], dtype=float),
            poses=poses,
            alive=alive,
            error=reference_errors(phases, poses, np.array(radii), dt),
        )

    return Result(summary, None, streams)
