"""``formations render``: snapshots A-D (the paper's Fig. 6), the heading dynamics at B, C, D
(Fig. 7) and the formation error E(t) of a recorded run, as PNG files.

Figures are drawn on matplotlib's Agg canvas directly: no pyplot, no display, no global backend.
"""

from __future__ import annotations

import math
import sys
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Polygon, Rectangle

from protocol.messages import Diag, TeamCommand, WorldMap
from recording.metrics import PhaseSpec, measure_phases, reference_errors
from recording.reader import RecordedMessage, Recording, iter_messages, read_recording
from recording.records import MapRecord, world_map

LETTERS = "ABCD"
RECENT_S = 15.0
"""How much of the robots' recent trails a snapshot's zoom keeps in view (s)."""
MARGIN_M = 0.6
FILL, EDGE = "0.65", "0.3"


def colour(robot: int) -> str:
    return f"C{robot % 10}"  # matplotlib's default cycle (tab10)


@dataclass
class Streams:
    """What the pictures need beyond read_recording: the diags, the target moves, the map."""

    world: WorldMap
    targets: list[tuple[float, tuple[float, float]]]
    diags: dict[int, list[Diag]] = field(default_factory=dict)

    def target_at(self, t: float) -> tuple[float, float]:
        return self.targets[max(0, bisect_right([s for s, _ in self.targets], t) - 1)][1]


def read_streams(recording: Recording) -> Streams:
    config = recording.config
    streams = Streams(config.world, [(0.0, config.target)])
    diag, command = msgspec.json.Decoder(Diag), msgspec.json.Decoder(TeamCommand)
    for item in (m for m in iter_messages(recording.path) if isinstance(m, RecordedMessage)):
        try:
            if item.topic.startswith("/robot/") and item.topic.endswith("/diag"):
                d = diag.decode(item.data)
                streams.diags.setdefault(d.robot, []).append(d)
            elif item.topic == "/team/command" and (c := command.decode(item.data)).target is not None:
                streams.targets.append((c.tick * config.dt, c.target))
            elif item.topic == "/world/map":
                streams.world = world_map(msgspec.json.decode(item.data, type=MapRecord))
        except (msgspec.DecodeError, msgspec.ValidationError):
            continue  # a malformed message: draw without it
    streams.targets.sort(key=lambda entry: entry[0])
    return streams


def run_phases(recording: Recording) -> list[PhaseSpec]:
    """The phases of the run's metadata (or the start formation as one phase) that began."""
    try:
        phases = msgspec.json.decode(recording.metadata["run"]["phases"], type=list[PhaseSpec])
    except (KeyError, msgspec.DecodeError):
        phases = [PhaseSpec(0, recording.config.formation, tuple(recording.config.relations))]
    return [p for p in phases if p.start_tick < len(recording.truths)]


def moments(recording: Recording, phases: Sequence[PhaseSpec]) -> list[float]:
    """Four snapshot times (s): the start, the phase switches, the end; the widest gaps halved."""
    end, dt = recording.truths[-1].t, recording.config.dt
    if end <= 0:
        return [0.0] * 4
    times = sorted({0.0, end} | {p.start_tick * dt for p in phases if 0 < p.start_tick * dt < end})
    while len(times) < 4:
        k = max(range(len(times) - 1), key=lambda k: times[k + 1] - times[k])
        times.insert(k + 1, round((times[k] + times[k + 1]) / 2, 6))
    inner = times[1:-1]
    return [times[0], inner[len(inner) // 3], inner[2 * len(inner) // 3], times[-1]]


def tick_index(recording: Recording, t: float) -> int:
    return min(len(recording.truths) - 1, max(0, round(t / recording.config.dt)))


def save(figure: Figure, path: Path) -> Path:
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=150)
    return path


def _windows(poses: np.ndarray, ticks: Sequence[int], dt: float) -> list[tuple[float, float, float, float]]:
    """A view per snapshot around the team and its recent trails, all of one size."""
    boxes = []
    for k in ticks:
        recent = poses[max(0, k - round(RECENT_S / dt)) : k + 1, :, :2].reshape(-1, 2)
        recent = recent[~np.isnan(recent).any(axis=1)]  # a robot a record leaves out
        if not len(recent):
            recent = np.zeros((1, 2))
        boxes.append((*recent.min(axis=0), *recent.max(axis=0)))
    width = max(b[2] - b[0] for b in boxes) + 2 * MARGIN_M
    height = max(b[3] - b[1] for b in boxes) + 2 * MARGIN_M
    width, height = max(width, 0.8 * height), max(height, 0.5 * width)
    return [
        ((b[0] + b[2] - width) / 2, (b[1] + b[3] - height) / 2, (b[0] + b[2] + width) / 2, (b[1] + b[3] + height) / 2)
        for b in boxes
    ]


def _draw_world(ax: Axes, world: WorldMap, target: tuple[float, float], view: tuple[float, float, float, float]) -> str:
    """Walls, obstacles and the target; a note (and an arrow at the edge) if the target is off view."""
    x0, y0, x1, y1 = world.bounds
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=3, ec="0.25", zorder=1))
    for cx, cy, r in world.circles:
        ax.add_patch(Circle((cx, cy), r, fc=FILL, ec=EDGE, zorder=1))
    for points in world.polygons:
        ax.add_patch(Polygon(points, closed=True, fc=FILL, ec=EDGE, zorder=1))
    ax.plot(*target, marker="x", ms=12, mew=3, color="k", zorder=5)
    cx, cy = (view[0] + view[2]) / 2, (view[1] + view[3]) / 2
    dx, dy = target[0] - cx, target[1] - cy
    reach = min(abs((view[2] - cx) / dx) if dx else math.inf, abs((view[3] - cy) / dy) if dy else math.inf)
    if reach >= 1:
        return ""
    ax.annotate(
        "",
        (cx + 0.99 * reach * dx, cy + 0.99 * reach * dy),
        zorder=6,
        xytext=(cx + 0.88 * reach * dx, cy + 0.88 * reach * dy),
        arrowprops={"arrowstyle": "-|>", "lw": 2},
    )
    return f", target off view at ({target[0]:g}, {target[1]:g})"


def snapshot_figure(recording: Recording, times: Sequence[float], streams: Streams | None = None) -> Figure:
    """Panels A, B, ... of the team at ``times`` (s), each zoomed to where the team is."""
    streams = streams or read_streams(recording)
    config, poses = recording.config, recording.poses()
    robots = sorted(config.robots, key=lambda r: r.id)
    ticks = [tick_index(recording, t) for t in times]
    views = _windows(poses, ticks, config.dt)
    aspect = (views[0][2] - views[0][0]) / (views[0][3] - views[0][1])
    rows, cols = math.ceil(len(times) / 2), min(2, len(times))
    figure = Figure(figsize=(11, 11 / cols / aspect * rows + 1.2), layout="constrained")
    axes = figure.subplots(rows, cols, squeeze=False).ravel()
    for ax, letter, k, view in zip(axes, LETTERS, ticks, views, strict=False):
        truth = recording.truths[k]
        note = _draw_world(ax, streams.world, streams.target_at(truth.t), view)
        alive = {r.id: r.alive for r in truth.robots}
        for i, robot in enumerate(robots):
            ax.plot(poses[: k + 1, i, 0], poses[: k + 1, i, 1], color=colour(robot.id), lw=1.2, alpha=0.8)
            x, y, phi = poses[k, i]
            ax.add_patch(
                Circle(
                    (x, y),
                    robot.radius,
                    ec="k",
                    lw=1,
                    zorder=3,
                    fc=colour(robot.id) if alive.get(robot.id, True) else "white",
                )
            )
            tip = 1.7 * robot.radius
            ax.plot([x, x + tip * math.cos(phi)], [y, y + tip * math.sin(phi)], color="k", lw=1.8, zorder=4)
        ax.set(xlim=view[::2], ylim=view[1::2], aspect="equal", xlabel="x (m)", ylabel="y (m)")
        ax.set_title(letter, loc="left", fontweight="bold", fontsize=15)
        ax.set_title(f"t = {truth.t:.1f} s{note}")
        ax.grid(True, lw=0.4, alpha=0.5)
    for ax in axes[len(times) :]:
        ax.remove()
    handles: list[Artist] = [
        *(Line2D([], [], marker="o", color=colour(r.id), mec="k", ms=9, label=f"robot {r.id}") for r in robots),
        Patch(fc=FILL, ec=EDGE, label="obstacle"),
        Line2D([], [], marker="x", ls="", color="k", mew=3, ms=10, label="target"),
    ]
    figure.legend(handles=handles, loc="outside lower center", ncol=len(handles), frameon=False)
    figure.suptitle(f"{config.scenario}: snapshots (discs to scale, heading ticks, trails)", fontsize=13)
    return figure


def _nearest(diags: Sequence[Diag], t: float) -> Diag:
    k = bisect_right([d.t_s for d in diags], t)
    return min(diags[max(0, k - 1) : k + 1], key=lambda d: abs(d.t_s - t))


def heading_figure(diags: dict[int, list[Diag]], times: Sequence[float], letters: str = "BCD") -> Figure:
    """One row per robot, one column per moment: phi-dot over phi, total and contributions."""
    ids = sorted(diags)
    figure = Figure(figsize=(4.2 * len(times), 2.5 * len(ids) + 1.0), layout="constrained")
    axes = figure.subplots(len(ids), len(times), squeeze=False, sharex=True)
    for col, (letter, t) in enumerate(zip(letters, times, strict=False)):
        for row, rid in enumerate(ids):
            ax, d = axes[row, col], _nearest(diags[rid], t)
            curves = (
                (d.field_obstacles, "obstacles", "--", "tab:red"),
                (d.field_formation, "formation / target", "-.", "tab:green"),
                (d.field_total, "total", "-", "k"),
            )
            for values, label, style, tint in curves:
                if values:  # sampled at phi_k = -pi + 2 pi k / n; closed at +pi
                    phi = -math.pi + 2 * math.pi * np.arange(len(values) + 1) / len(values)
                    total = tint == "k"
                    ax.plot(
                        phi,
                        [*values, values[0]],
                        style,
                        color=tint,
                        label=label,
                        lw=2.2 if total else 1.5,
                        zorder=2 if total else 3,
                    )
            ax.axhline(0, color="0.5", lw=0.8)
            ax.axvline(math.remainder(d.phi, 2 * math.pi), color=colour(rid), lw=2, label="current heading φ")
            ax.set_title(f"{letter}: robot {rid} ({d.regime}), t = {d.t_s:.1f} s", fontsize=10)
            ax.set(
                xlim=(-math.pi, math.pi),
                xticks=np.linspace(-math.pi, math.pi, 5),
                xticklabels=["-π", "-π/2", "0", "π/2", "π"],
                xlabel="heading φ (rad)" if row == len(ids) - 1 else "",
                ylabel="dφ/dt (rad/s)" if col == 0 else "",
            )
            ax.grid(True, lw=0.4, alpha=0.5)
    figure.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=4, frameon=False)
    figure.suptitle("Heading direction dynamics at the moments B, C, D of the snapshots", fontsize=13)
    return figure


def error_figure(recording: Recording, phases: Sequence[PhaseSpec]) -> Figure:
    """E(t), each phase's tolerance (dashed), the phase starts and the settled moments."""
    config, poses = recording.config, recording.poses()
    radii = np.array([r.radius for r in sorted(config.robots, key=lambda r: r.id)])
    errors = reference_errors(phases, poses, radii, config.dt)
    results = measure_phases(phases, poses, radii, config.dt)
    t = np.array([truth.t for truth in recording.truths])
    figure = Figure(figsize=(10, 4), layout="constrained")
    ax = figure.subplots()
    ax.plot(t, errors, color="k", lw=1.3, label="E(t) = max$_i$ e$_i$")
    top = max(float(errors.max()), 0.05) * 1.15
    for k, (spec, result) in enumerate(zip(phases, results, strict=False)):
        start = spec.start_tick * config.dt
        end = phases[k + 1].start_tick * config.dt if k + 1 < len(phases) else float(t[-1])
        scales = [r.d + radii[r.robot] + radii[r.leader] for r in spec.relations if r.leader is not None]
        if scales:
            ax.hlines(
                spec.tolerance * min(scales),
                start,
                end,
                colors="tab:red",
                linestyles="--",
                label="tolerance (0.1 · min D$_i$)",
            )
        ax.axvline(start, color="0.4", lw=0.9, ls=":")
        ax.annotate(
            spec.formation,
            (start, top),
            xytext=(4, -4),
            textcoords="offset points",
            va="top",
            fontsize=10,
            fontweight="bold",
        )
        if result.settling_s is not None:
            settled = start + result.settling_s
            ax.plot([settled], [errors[tick_index(recording, settled)]], "v", color="tab:green", ms=9, label="settled")
    ax.set(
        xlim=(0, float(t[-1])),
        ylim=(0, top),
        xlabel="time t (s)",
        ylabel="formation error E (m)",
        title=f"{config.scenario}: formation error",
    )
    ax.grid(True, lw=0.4, alpha=0.5)
    unique = {label: handle for handle, label in zip(*ax.get_legend_handles_labels(), strict=True)}
    figure.legend(list(unique.values()), list(unique), loc="outside lower center", ncol=len(unique), frameon=False)
    return figure


def render(path: str | Path, out_dir: str | Path) -> list[Path]:
    """Write snapshots.png, heading-dynamics.png (if the run has diags), formation-error.png."""
    recording = read_recording(path)
    (out := Path(out_dir)).mkdir(parents=True, exist_ok=True)
    streams, phases = read_streams(recording), run_phases(recording)
    times = moments(recording, phases)
    written = [save(snapshot_figure(recording, times, streams), out / "snapshots.png")]
    if streams.diags:
        written.append(save(heading_figure(streams.diags, times[1:]), out / "heading-dynamics.png"))
    else:
        print(f"warning: {path}: no /robot/<id>/diag messages, heading-dynamics.png not written", file=sys.stderr)
    written.append(save(error_figure(recording, phases), out / "formation-error.png"))
    return written
