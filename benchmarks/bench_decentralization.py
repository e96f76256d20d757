"""Decentralization, measured: one agent's cost per tick against the team size and the obstacles.

Usage: python benchmarks/bench_decentralization.py [--max-n 256] [--ticks 300] [--repeats 3]
       [--world-max 10000] [--plot docs/decentralization.png]

For N = 2, 4, ..., max-n robots in a column (robot 0 leads, robot k follows k - 1) and
0, 50 and 500 circles in a fixed field ahead of the team (the same circles for every N),
an in-process lockstep run measures robot 1 (behind the team leader, with robot 2 behind
it): its compute time per tick (all its callbacks: decoding, the step, encoding; median and
p99 over the ticks), the messages and bytes it receives and sends per tick, and its
subscriptions; and the whole run's ticks/s.  Then the world's step (sensors, motion,
collisions) for up to world-max robots.  Every figure is the
median over the repeats (run in turn, so machine noise spreads over all of them) with the
range.  The claim holds if the agent's median cost at the largest N with 500 obstacles is
within 1.2 times its cost at N = 2 with none: the script prints that ratio and the verdict
(and the same ratio of the fastest repeats, the ones the machine's other jobs disturbed least),
and splits it into the team's share (largest N against N = 2, the same obstacles) and the
obstacles' share (500 obstacles against none, N = 2).

Robot 1's compute is timed with its inputs replayed to its agent alone, as in its own OS
process: inside the in-process run the N - 1 other agents evict its caches between two of
its callbacks, which the "shared" column shows.  The replay checks that the agent sends
exactly what it sent in the run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agents.node import AgentNode
from agents.params import Params
from deploy.inprocess import InProcessPacer
from deploy.runconfig import run_config, scenario_params, schedule
from deploy.scenario import parse_scenario
from protocol.bus import Callback, InProcessBus
from protocol.codec import decode, encode
from protocol.keys import Keys
from protocol.messages import RunConfig, Sense
from world.arena import make_arena
from world.node import WorldNode
from world.physics import resolve_collisions, step_unicycle
from world.sensors import SensorLayout, read_ir
from world.ticks import run_ticks

ROBOT = 1
"""The measured agent."""
OBSTACLES = (0, 50, 500)
FIELD = (-4.0, -15.0, 56.0, 15.0)
"""Where the circles are: around the head of the team (whose column starts at x <= 0) and ahead."""
LANE = 0.45
"""Half the width of the start lane (y = 0, x < 0.5) kept clear of circles."""
WARM_UP = 5
"""Ticks left out of the figures (the first ones carry the run's set-up)."""
LIMIT = 1.2


def circles(count: int, seed: int = 7) -> list[tuple[float, float, float]]:
    """``count`` circles of radius 0.1-0.3 m in FIELD, spaced so that a robot fits between any two,
    clear of the start lane (the same circles for every team)."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = FIELD
    out: list[tuple[float, float, float]] = []
    while len(out) < count:
        r = float(rng.uniform(0.1, 0.3))
        x, y = float(rng.uniform(xmin + r, xmax - r)), float(rng.uniform(ymin + r, ymax - r))
        if x < 0.5 and abs(y) < r + LANE:
            continue
        if all((x - cx) ** 2 + (y - cy) ** 2 >= (r + cr + 0.3) ** 2 for cx, cy, cr in out):
            out.append((round(x, 3), round(y, 3), round(r, 3)))
    return out


def scenario_text(n: int, obstacles: int, ticks: int) -> str:
    """A column of n robots at 0.5 m behind (0, 0) heading +x, toward a target beyond the field."""
    tail = 0.7 * n + 3.0
    rows = ",\n  ".join(f"[{x}, {y}, {r}]" for x, y, r in circles(obstacles))
    return f"""
[scenario]
name = "decentralization-{n}-{obstacles}"
duration_s = {ticks * 0.05:.2f}
seed = 1
[team]
count = {n}
radius = 0.1
start_formation = "column"
start_pose = [0.0, 0.0, 0.0]
start_d = 0.5
[arena]
bounds = [{-tail}, -16.0, 64.0, 16.0]
circles = [
  {rows}
]
[target]
at = [63.0, 0.0]
[[phase]]
at_s = 0
formation = "column"
d = 0.5
"""


class _Metered:
    def __init__(self, meter: Meter, inner: object) -> None:
        self.meter, self.inner, self.active = meter, inner, True

    def undeclare(self) -> None:
        if self.active:
            self.active = False
            self.meter.subscriptions -= 1
            self.inner.undeclare()  # type: ignore[attr-defined]


@dataclass
class Meter:
    """One agent's side of the in-process bus: its callbacks timed, its traffic counted, per tick."""

    bus: InProcessBus
    subscriptions: int = 0
    ns: int = 0
    traffic: list[int] = field(default_factory=lambda: [0, 0, 0, 0])
    """received messages, received bytes, sent messages, sent bytes (this tick)."""
    ticks: list[tuple[int, int, int, int, int, int]] = field(default_factory=list)
    """(ns, received, bytes in, sent, bytes out, subscriptions) of every tick."""
    inbox: list[list[tuple[str, bytes]]] = field(default_factory=lambda: [[]])
    """What the agent received, tick by tick (the last list is the current tick's)."""
    outbox: list[list[tuple[str, bytes]]] = field(default_factory=lambda: [[]])
    """What it sent, tick by tick."""

    def publish(self, key: str, payload: bytes) -> None:
        self.traffic[2] += 1
        self.traffic[3] += len(payload)
        self.outbox[-1].append((key, payload))
        self.bus.publish(key, payload)

    def subscribe(self, key_expr: str, callback: Callback) -> _Metered:
        def timed(key: str, payload: bytes) -> None:
            self.traffic[0] += 1
            self.traffic[1] += len(payload)
            self.inbox[-1].append((key, payload))
            started = time.perf_counter_ns()
            callback(key, payload)
            self.ns += time.perf_counter_ns() - started

        self.subscriptions += 1
        return _Metered(self, self.bus.subscribe(key_expr, timed))

    def has_subscribers(self, key: str) -> bool:
        return self.bus.has_subscribers(key)

    def advertise(self, key: str) -> None:
        self.bus.advertise(key)

    def close(self) -> None:
        """The shared bus is closed by its owner."""

    def end_tick(self) -> None:
        self.ticks.append((self.ns, *self.traffic, self.subscriptions))  # type: ignore[arg-type]
        self.ns, self.traffic = 0, [0, 0, 0, 0]
        self.inbox.append([])
        self.outbox.append([])


@dataclass(frozen=True)
class Sample:
    """One run: robot 1's per-tick figures and the run's rate."""

    n: int
    obstacles: int
    median_us: float
    """Robot 1's agent in a process of its own (its inputs replayed): the deployment's cost."""
    p99_us: float
    shared_median_us: float
    """Robot 1's agent in the in-process run, sharing the process (and the caches) with N - 1 agents."""
    returns: float
    """Its sensors with a return (anything within range), per tick: what its step works on."""
    received: float
    bytes_in: float
    sent: float
    bytes_out: float
    subscriptions: int
    ticks_per_s: float


def replay(
    config: RunConfig, params: Params, keys: Keys, recorded: Meter, meter_type: type[Meter] | None = None
) -> Meter:
    """Robot 1's agent alone on a bus of its own, fed what it received in the run, tick by tick,
    as in its own OS process; RuntimeError unless it sends exactly what it sent in the run.
    ``meter_type``: the Meter (sub)class around the agent."""
    bus = InProcessBus()
    meter = (meter_type or Meter)(bus)
    node = AgentNode(meter, keys, ROBOT, config, params)
    for messages in recorded.inbox[:-1]:
        for key, payload in messages:
            bus.publish(key, payload)
        bus.pump()
        meter.end_tick()
    node.close()
    if meter.outbox[:-1] != recorded.outbox[:-1]:  # the last tick of the run has no end_tick
        raise RuntimeError(f"the replayed agent of {keys.run} sent other messages than in the run")
    return meter


def _figures(meter: Meter) -> np.ndarray:
    return np.array(meter.ticks[WARM_UP:], dtype=float)


def record(n: int, obstacles: int, ticks: int) -> tuple[RunConfig, Params, Keys, Meter, float]:
    """One in-process lockstep run of n robots among ``obstacles`` circles, robot 1 metered:
    its configuration, parameters, keys, robot 1's meter and the run's wall time (s)."""
    scenario = parse_scenario(scenario_text(n, obstacles, ticks))
    params = scenario_params(scenario)
    keys = Keys(f"decentralization-{n}-{obstacles}")
    config = run_config(scenario, keys.run, params)
    bus = InProcessBus()
    meter = Meter(bus)
    world = WorldNode(bus, keys, config)
    agents = [AgentNode(meter if r.id == ROBOT else bus, keys, r.id, config, params) for r in config.robots]
    for command in schedule(scenario):
        bus.publish(keys.team_command(), encode(command))
    started = time.perf_counter()
    try:
        run_ticks(world, scenario.ticks, InProcessPacer(bus, world, scenario.ticks, None, meter.end_tick))
    finally:
        wall_s = time.perf_counter() - started
        for agent in agents:
            agent.close()
        world.close()
    return config, params, keys, meter, wall_s


def calls_per_tick(n: int, obstacles: int, ticks: int) -> float:
    """Robot 1's work per tick counted, not timed: the median number of Python and C function
    calls in a tick of its replay (its agent's, and the few of the meter around it): the same
    on any machine, however busy."""
    config, params, keys, meter = record(n, obstacles, ticks)[:4]
    counts: list[int] = []
    calls = [0]

    def count(frame: object, event: str, arg: object) -> None:
        if event in ("call", "c_call"):
            calls[0] += 1

    class Counted(Meter):
        def end_tick(self) -> None:
            counts.append(calls[0])
            calls[0] = 0
            super().end_tick()

    sys.setprofile(count)
    try:
        replay(config, params, keys, meter, Counted)
    finally:
        sys.setprofile(None)
    return float(np.median(counts[WARM_UP:]))


def run(n: int, obstacles: int, ticks: int) -> Sample:
    """One in-process lockstep run of n robots among ``obstacles`` circles, robot 1 metered,
    then robot 1's inputs replayed to its agent alone."""
    config, params, keys, meter, wall_s = record(n, obstacles, ticks)
    shared = _figures(meter)
    alone = _figures(replay(config, params, keys, meter))
    us = alone[:, 0] / 1e3
    received, bytes_in, sent, bytes_out = (float(shared[:, k].mean()) for k in range(1, 5))
    senses = [decode(p, Sense) for tick in meter.inbox[WARM_UP:] for key, p in tick if key == keys.sense(ROBOT)]
    returns = float(np.mean([sum(d < config.sensors.range_m for d in s.ir_m) for s in senses]))
    return Sample(
        n,
        obstacles,
        median_us=float(np.median(us)),
        p99_us=float(np.percentile(us, 99)),
        shared_median_us=float(np.median(shared[:, 0])) / 1e3,
        returns=returns,
        received=received,
        bytes_in=bytes_in,
        sent=sent,
        bytes_out=bytes_out,
        subscriptions=int(shared[:, 5].max()),
        ticks_per_s=config.ticks / wall_s,
    )


@dataclass(frozen=True)
class Figure:
    """The median over repeats, and the range."""

    median: float
    low: float
    high: float

    @classmethod
    def of(cls, values: Sequence[float]) -> Figure:
        return cls(statistics.median(values), min(values), max(values))

    def text(self, digits: int = 1) -> str:
        return f"{self.median:.{digits}f} ({self.low:.{digits}f}-{self.high:.{digits}f})"


@dataclass(frozen=True)
class Row:
    n: int
    obstacles: int
    median_us: Figure
    p99_us: Figure
    shared_median_us: Figure
    returns: float
    received: float
    bytes_in: float
    sent: float
    bytes_out: float
    subscriptions: int
    ticks_per_s: Figure


def team_sizes(max_n: int) -> list[int]:
    return [2**k for k in range(1, max_n.bit_length()) if 2**k <= max_n]


def measure_agents(max_n: int, ticks: int, repeats: int, obstacles: Sequence[int] = OBSTACLES) -> list[Row]:
    """Every (N, obstacles) ``repeats`` times, in turn; one Row per (N, obstacles)."""
    configs = [(n, k) for n in team_sizes(max_n) for k in obstacles]
    samples: dict[tuple[int, int], list[Sample]] = {c: [] for c in configs}
    for _ in range(repeats):
        for n, k in configs:
            samples[n, k].append(run(n, k, ticks))
    rows = []
    for (n, k), group in samples.items():
        rows.append(
            Row(
                n,
                k,
                Figure.of([s.median_us for s in group]),
                Figure.of([s.p99_us for s in group]),
                Figure.of([s.shared_median_us for s in group]),
                statistics.median(s.returns for s in group),
                statistics.median(s.received for s in group),
                statistics.median(s.bytes_in for s in group),
                statistics.median(s.sent for s in group),
                statistics.median(s.bytes_out for s in group),
                max(s.subscriptions for s in group),
                Figure.of([s.ticks_per_s for s in group]),
            )
        )
    return rows


def cost(rows: Sequence[Row], n: int, obstacles: int) -> float:
    """The agent's median compute per tick (us) at (n, obstacles)."""
    return next(r.median_us.median for r in rows if r.n == n and r.obstacles == obstacles)


def fastest(rows: Sequence[Row], n: int, obstacles: int) -> float:
    """The agent's median compute per tick (us) at (n, obstacles) in its fastest repeat: the one the
    machine's other jobs disturbed least (the work is the same in every repeat)."""
    return next(r.median_us.low for r in rows if r.n == n and r.obstacles == obstacles)


def flatness(rows: Sequence[Row]) -> tuple[float, int, int]:
    """(the claim's ratio: cost at the largest N with the most obstacles / cost at N = 2 with none,
    that N, those obstacles)."""
    n, obstacles = max(r.n for r in rows), max(r.obstacles for r in rows)
    return cost(rows, n, obstacles) / cost(rows, 2, 0), n, obstacles


def team_flatness(rows: Sequence[Row], base: int = 2) -> dict[int, float]:
    """Per obstacle count: cost at the largest N / cost at N = ``base`` (the team's share of the claim)."""
    n = max(r.n for r in rows)
    return {k: cost(rows, n, k) / cost(rows, base, k) for k in sorted({r.obstacles for r in rows})}


def world_step(n: int, obstacles: int, steps: int, seed: int = 0) -> float:
    """Median ms of the world's step (read_ir, step_unicycle, resolve_collisions; as
    benchmarks/bench_world.py) for n robots on a jittered 1 m grid and circles of radius
    0.1-0.3 m at the centres of randomly chosen grid cells (clear of every robot)."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(max(n, obstacles)))) + 1
    cells = np.array([(i, j) for i in range(side) for j in range(side)], dtype=float)
    robots = cells[:n] + rng.uniform(-0.2, 0.2, (n, 2))
    centres = cells[rng.choice(len(cells), obstacles, replace=False)] + 0.5
    circles = [(float(x), float(y), float(rng.uniform(0.1, 0.3))) for x, y in centres]
    arena = make_arena((-1.0, -1.0, side + 1.0, side + 1.0), circles, [])
    poses = np.column_stack([robots, rng.uniform(-np.pi, np.pi, n)])
    layout = SensorLayout(np.linspace(-np.pi / 2, np.pi / 2, 11), np.pi / 10, 5, 0.8, 0.01)
    radii = np.full(n, 0.1)
    times = []
    for _ in range(steps):
        v, omega = rng.uniform(0.0, 0.3, n), rng.uniform(-1.0, 1.0, n)
        started = time.perf_counter()
        read_ir(poses, radii, layout, arena, rng)
        poses, _ = resolve_collisions(step_unicycle(poses, v, omega, 0.05), radii, arena)
        times.append(time.perf_counter() - started)
    return float(np.median(times)) * 1e3


def measure_world(max_robots: int, repeats: int, obstacles: Sequence[int] = OBSTACLES) -> list[tuple[int, int, Figure]]:
    """(robots, circles, step ms) for 2, 16, 128, 1024, 4096 and max_robots robots."""
    sizes = [n for n in (2, 16, 128, 1024, 4096) if n < max_robots] + [max_robots]
    out = []
    for n in sizes:
        steps = max(5, min(200, 20_000 // n))
        for k in obstacles:
            out.append((n, k, Figure.of([world_step(n, k, steps) for _ in range(repeats)])))
    return out


def render(rows: Sequence[Row], world: Sequence[tuple[int, int, Figure]]) -> str:
    lines = [
        f"robot {ROBOT}'s agent per tick (median over repeats, range in brackets); compute: in a process of "
        "its own (its inputs replayed); shared: in the in-process run, beside the N - 1 other agents",
        f"{'N':>4} {'obst.':>5} {'compute median us':>22} {'compute p99 us':>22} {'shared median us':>22} "
        f"{'returns':>7} {'recv msg':>8} {'recv B':>7} {'sent msg':>8} {'sent B':>7} {'subs':>4} {'run ticks/s':>18}",
    ]
    for r in rows:
        lines.append(
            f"{r.n:4d} {r.obstacles:5d} {r.median_us.text():>22} {r.p99_us.text():>22} "
            f"{r.shared_median_us.text():>22} {r.returns:7.2f} {r.received:8.2f} {r.bytes_in:7.1f} {r.sent:8.2f} "
            f"{r.bytes_out:7.1f} {r.subscriptions:4d} {r.ticks_per_s.text(0):>18}"
        )
    lines += ["", "the world's step (sensors, motion, collisions), ms", f"{'robots':>7} {'circles':>7} {'step ms':>24}"]
    lines += [f"{n:7d} {k:7d} {f.text(3):>24}" for n, k, f in world]
    ratio, n, obstacles = flatness(rows)
    verdict = "holds" if ratio <= LIMIT else "does NOT hold"
    shares = ", ".join(f"{k} obstacles {v:.3f}" for k, v in team_flatness(rows).items())
    shares_4 = ", ".join(f"{k} obstacles {v:.3f}" for k, v in team_flatness(rows, 4).items())
    local = cost(rows, 2, obstacles) / cost(rows, 2, 0)
    lines += [
        "",
        f"flatness (the claim): agent cost at N = {n} with {obstacles} obstacles / at N = 2 with none = "
        f"{cost(rows, n, obstacles):.1f} / {cost(rows, 2, 0):.1f} us = {ratio:.3f}",
        f"verdict: the claim (within {LIMIT}x) {verdict}",
        f"the same, fastest repeat against fastest repeat: {fastest(rows, n, obstacles):.1f} / "
        f"{fastest(rows, 2, 0):.1f} us = {fastest(rows, n, obstacles) / fastest(rows, 2, 0):.3f}",
        f"the team's share: cost at N = {n} / at N = 2, same obstacles: {shares}",
        f"the team's share from N = 4 (robot {ROBOT} has a follower to place, C8, from N = 3): "
        f"cost at N = {n} / at N = 4, same obstacles: {shares_4}",
        f"the obstacles' share: cost at N = 2 with {obstacles} / with none: {local:.3f}",
    ]
    return "\n".join(lines)


def plot(rows: Sequence[Row], world: Sequence[tuple[int, int, Figure]], path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure

    figure = MplFigure(figsize=(12, 12), layout="constrained")
    (ax_cost, ax_msgs), (ax_shared, ax_rate), (ax_world, ax_none) = figure.subplots(3, 2)
    ax_none.axis("off")
    for k, count in enumerate(OBSTACLES):
        group = [r for r in rows if r.obstacles == count]
        if not group:
            continue
        ns = [r.n for r in group]
        med = np.array([r.median_us.median for r in group])
        err = [med - [r.median_us.low for r in group], [r.median_us.high for r in group] - med]
        ax_cost.errorbar(ns, med, yerr=err, marker="o", color=f"C{k}", label=f"median, {count} obstacles")
        ax_cost.plot(ns, [r.p99_us.median for r in group], ":", marker=".", color=f"C{k}", label=f"p99, {count}")
        ax_shared.plot(
            ns, [r.shared_median_us.median for r in group], "--", marker="x", color=f"C{k}", label=f"{count} obstacles"
        )
        ax_rate.plot(ns, [r.ticks_per_s.median for r in group], marker="o", color=f"C{k}", label=f"{count} obstacles")
        if count == 0:
            ax_msgs.plot(ns, [r.received for r in group], marker="o", label="messages received")
            ax_msgs.plot(ns, [r.sent for r in group], marker="s", label="messages sent")
            ax_msgs.plot(ns, [r.subscriptions for r in group], marker="^", label="subscriptions")
            twin = ax_msgs.twinx()
            twin.plot(ns, [r.bytes_in for r in group], "--", color="C3", label="bytes received")
            twin.plot(ns, [r.bytes_out for r in group], "--", color="C4", label="bytes sent")
            twin.set_ylabel("bytes per tick")
            twin.set_ylim(0, max(r.bytes_in + r.bytes_out for r in group) * 1.3)
            twin.legend(fontsize=7, loc="lower right")
    for k, count in enumerate(OBSTACLES):
        points = [(n, f) for n, c, f in world if c == count]
        if points:
            ax_world.plot([n for n, _ in points], [f.median for _, f in points], marker="o", color=f"C{k}")
            ax_world.lines[-1].set_label(f"{count} circles")
    ax_cost.set_title(f"robot {ROBOT}'s agent in a process of its own: compute per tick")
    ax_shared.set_title(f"robot {ROBOT}'s agent inside the in-process run (shared caches): median")
    ax_shared.set_ylabel("us per tick")
    ax_shared.set_yscale("log")
    ax_cost.set_ylabel("us per tick")
    ax_cost.set_yscale("log")
    ax_msgs.set_title(f"robot {ROBOT}'s agent: traffic per tick (0 obstacles; the same with any)")
    ax_msgs.set_ylabel("messages / subscriptions")
    ax_msgs.set_ylim(0, 4)
    ax_world.set_title("the world's step")
    ax_world.set_xlabel("robots")
    ax_world.set_ylabel("ms per step")
    ax_world.set_yscale("log")
    ax_rate.set_title("in-process run (world, every agent, bus)")
    ax_rate.set_ylabel("ticks/s")
    ax_rate.set_yscale("log")
    for ax in (ax_cost, ax_msgs, ax_shared, ax_world, ax_rate):
        ax.set_xscale("log", base=2)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    for ax in (ax_cost, ax_msgs, ax_shared, ax_rate):
        ax.set_xlabel("robots in the team (N)")
    ratio, n, obstacles = flatness(rows)
    figure.suptitle(
        f"Decentralization: one agent's cost at N = {n} with {obstacles} obstacles is {ratio:.2f}x "
        "its cost at N = 2 with none"
    )
    FigureCanvasAgg(figure)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--max-n", type=int, default=256, help="largest team (a power of 2; default 256)")
    parser.add_argument("--ticks", type=int, default=300, help="ticks per run (default 300)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--world-max", type=int, default=10_000, help="largest world (default 10,000 robots)")
    parser.add_argument("--plot", type=Path, help="write the plot there (e.g. docs/decentralization.png)")
    args = parser.parse_args(argv)
    rows = measure_agents(args.max_n, args.ticks, args.repeats)
    world = measure_world(args.world_max, args.repeats)
    print(render(rows, world))
    if args.plot is not None:
        print(f"plot: {plot(rows, world, args.plot)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
