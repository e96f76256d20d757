"""Dask distributed against Ray on this machine: install weight, start-up, per-task overhead.

Usage: python benchmarks/bench_cluster_engines.py --engine dask|ray [--repeats 3]
(run it with the Python of an environment where that engine is installed).

Prints, as the median over repeats with the range:
- the install weight: the engine's distribution and everything it requires (recursively)
  that is not in the Python standard library, in MB on disk, and the number of distributions;
- the import time of the engine's client module;
- the start-up time of a local cluster of 2 worker processes, until it has run one task;
- the per-task overhead: 200 no-op tasks submitted at once (throughput, ms per task) and
  50 round trips of one task each (latency, ms);
- whether a task may start OS processes: ``subprocess`` (what deploy/supervisor.py uses)
  and ``multiprocessing`` (refused in a daemonic worker process).
"""

from __future__ import annotations

import argparse
import importlib.metadata as metadata
import multiprocessing
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

TASKS = 200
ROUND_TRIPS = 50
DISTRIBUTION = {"dask": "distributed", "ray": "ray"}


def noop(x: int) -> int:
    return x


def child_processes() -> dict[str, Any]:
    """In a worker: is it daemonic, and may it start a subprocess and a multiprocessing child?"""
    out: dict[str, Any] = {"daemon": multiprocessing.current_process().daemon}
    out["subprocess"] = subprocess.run([sys.executable, "-c", "print(7)"], capture_output=True).stdout.strip() == b"7"
    try:
        child = multiprocessing.get_context("spawn").Process(target=time.sleep, args=(0.0,))
        child.start()
        child.join()
        out["multiprocessing"] = child.exitcode == 0
    except AssertionError as error:  # "daemonic processes are not allowed to have children"
        out["multiprocessing"] = f"refused: {error}"
    return out


def install_weight(name: str) -> tuple[float, int]:
    """(MB on disk, distributions) of ``name`` and its requirements, recursively (extras off)."""
    seen: set[str] = set()
    todo = [name]
    size = 0
    while todo:
        dist_name = re.split(r"[ ;<>=!~\[(]", todo.pop(), maxsplit=1)[0].lower().replace("_", "-")
        if dist_name in seen:
            continue
        try:
            dist = metadata.distribution(dist_name)
        except metadata.PackageNotFoundError:
            continue
        seen.add(dist_name)
        for file in dist.files or []:
            path = Path(str(file.locate()))
            if path.is_file():
                size += path.stat().st_size
        todo += [r for r in dist.requires or [] if "extra ==" not in r]
    return size / 1e6, len(seen)


def timed(fn: Callable[[], object]) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


class Dask:
    def __init__(self) -> None:
        from dask.distributed import Client, LocalCluster

        started = time.perf_counter()
        self.cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
        self.client = Client(self.cluster)
        self.client.submit(noop, 0, pure=False).result()
        self.startup_s = time.perf_counter() - started

    def burst(self) -> None:
        self.client.gather(self.client.map(noop, range(TASKS), pure=False))

    def one(self) -> None:
        self.client.submit(noop, 0, pure=False).result()

    def children(self) -> dict[str, Any]:
        result: dict[str, Any] = self.client.submit(child_processes, pure=False).result()
        return result

    def close(self) -> None:
        self.client.close()
        self.cluster.close()


class Ray:
    def __init__(self) -> None:
        import ray

        self.ray = ray
        started = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        self.remote_noop = ray.remote(noop)
        self.remote_children = ray.remote(child_processes)
        ray.get(self.remote_noop.remote(0))
        self.startup_s = time.perf_counter() - started

    def burst(self) -> None:
        self.ray.get([self.remote_noop.remote(i) for i in range(TASKS)])

    def one(self) -> None:
        self.ray.get(self.remote_noop.remote(0))

    def children(self) -> dict[str, Any]:
        result: dict[str, Any] = self.ray.get(self.remote_children.remote())
        return result

    def close(self) -> None:
        self.ray.shutdown()


def summary(values: Sequence[float], scale: float = 1.0) -> str:
    v = [x * scale for x in values]
    return f"{statistics.median(v):8.2f}  ({min(v):.2f}-{max(v):.2f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--engine", choices=["dask", "ray"], required=True)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    mb, dists = install_weight(DISTRIBUTION[args.engine])
    module = "dask.distributed" if args.engine == "dask" else "ray"
    import_s = float(
        subprocess.run(
            [
                sys.executable,
                "-c",
                f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)",
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    )
    engine: type[Dask | Ray] = Dask if args.engine == "dask" else Ray
    startups, bursts, trips = [], [], []
    children: dict[str, Any] = {}
    for _ in range(args.repeats):
        cluster = engine()
        startups.append(cluster.startup_s)
        bursts.append(timed(cluster.burst) / TASKS)
        trips.append(statistics.median(timed(cluster.one) for _ in range(ROUND_TRIPS)))
        children = cluster.children()
        cluster.close()
    version = metadata.version(DISTRIBUTION[args.engine])
    print(f"engine {args.engine} ({DISTRIBUTION[args.engine]} {version}), Python {sys.version.split()[0]}")
    print(f"install weight            {mb:8.1f} MB in {dists} distributions")
    print(f"import {module:18} {import_s:8.2f} s")
    print(f"2-worker start-up (s)     {summary(startups)}")
    print(f"{TASKS} no-op tasks (ms/task) {summary(bursts, 1e3)}")
    print(f"one-task round trip (ms)  {summary(trips, 1e3)}")
    print(f"worker: {children}")


if __name__ == "__main__":
    main()
