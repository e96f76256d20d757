"""Sweeps and atlases on a Dask cluster give what the local worker processes give (deploy/cluster.py)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy.atlas import make_atlas, run_atlas
from deploy.cli import main
from deploy.cluster import ClusterError, PointError, parse_local, run_points
from deploy.sweep import sweep

CASES = Path(__file__).parents[1] / "cases"
COLUMN_4 = str(CASES / "column-4.toml")  # 4 robots, 10 s: a short point


def _csv(path: Path, folder: Path) -> list[str]:
    """The CSV's lines with the run's folder taken out of the mcap column."""
    return path.read_text().replace(str(folder), "OUT").splitlines()


def test_sweep_on_a_local_dask_cluster_gives_the_local_csv(tmp_path: Path) -> None:
    """A 2 x 2 x 2 grid (latency x drop x seed): the same CSV, row order too, and the same files."""
    grid = ([0.0, 2.0], [0.0, 0.2], 2, [False])
    local, _, _ = sweep(COLUMN_4, *grid, tmp_path / "local", jobs=2, quiet=True)
    on_dask, _, _ = sweep(COLUMN_4, *grid, tmp_path / "dask", quiet=True, cluster="local:2")
    assert len(local) == 8
    assert len({(o.latency, o.drop, o.seed) for o in local}) == 8
    assert any(o.dropped > 0 for o in local), "the drop levels must change the runs"
    assert _csv(tmp_path / "dask" / "sweep.csv", tmp_path / "dask") == _csv(
        tmp_path / "local" / "sweep.csv", tmp_path / "local"
    )
    names = sorted(p.name for p in (tmp_path / "local").glob("*.mcap"))
    assert len(names) == 8
    assert sorted(p.name for p in (tmp_path / "dask").glob("*.mcap")) == names
    assert all(Path(o.mcap).stat().st_size > 0 for o in on_dask)


def test_atlas_on_a_local_dask_cluster_gives_the_local_outcomes(tmp_path: Path) -> None:
    """The same outcomes in the same order (all but the wall time of each run)."""
    atlas = make_atlas(["free", "switch"], 1, atlas_seed=3, max_team=4)
    local = run_atlas(atlas, ["corrected"], jobs=2, quiet=True, partial=tmp_path / "local.csv")
    on_dask = run_atlas(atlas, ["corrected"], quiet=True, partial=tmp_path / "dask.csv", cluster="local:2")
    strip = [o.__class__(**{**vars(o), "wall_s": 0.0}) for o in local]
    assert [o.__class__(**{**vars(o), "wall_s": 0.0}) for o in on_dask] == strip
    assert len((tmp_path / "dask.csv").read_text().splitlines()) == 1 + len(atlas)


def test_a_failing_point_names_its_index_on_both_executors() -> None:
    for cluster in (None, "local:1"):
        with pytest.raises(PointError, match="point 2 raised ValueError") as caught:
            list(run_points(int, [("1",), ("2",), ("x",), ("4",)], cluster, jobs=1))
        assert caught.value.index == 2 and "'x'" in str(caught.value)


@pytest.mark.parametrize(
    ("value", "expected"),
    [("local", 0), ("local:3", 3), ("tcp://127.0.0.1:8786", None), ("127.0.0.1:8786", None)],
)
def test_cluster_values(value: str, expected: int | None) -> None:
    assert parse_local(value) == expected


@pytest.mark.parametrize("value", ["local:0", "local:x", "local:999"])
def test_a_bad_local_worker_count_is_refused(value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ClusterError):
        parse_local(value)
    code = main(["sweep", COLUMN_4, "--seeds", "1", "--out", str(tmp_path / "s"), "--quiet", "--cluster", value])
    err = capsys.readouterr().err
    assert code == 2
    assert f"--cluster {value}" in err and "1 to 256" in err and "Traceback" not in err


def test_an_address_without_a_scheduler_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    with socket.socket() as probe:  # a free loopback port, closed again: nothing listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    args = ["--quiet", "--cluster", address]
    assert main(["sweep", COLUMN_4, "--seeds", "1", "--out", str(tmp_path / "s"), *args]) == 2
    err = capsys.readouterr().err
    assert f"--cluster {address}: no Dask scheduler answers there" in err and "Traceback" not in err
    assert main(["atlas", "--cases", "1", "--families", "free", "--out", str(tmp_path / "a"), *args]) == 2
    assert f"--cluster {address}: no Dask scheduler answers there" in capsys.readouterr().err


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.mark.multiprocess
def test_lockstep_points_run_on_a_separate_dask_worker(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A scheduler and one worker started as `dask` commands (a daemonic worker, Dask's default):
    points with one OS process per robot run there and give the in-process CSV."""
    bin_dir = Path(sys.executable).parent
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    scheduler_file = tmp_path / "scheduler.json"
    scheduler = subprocess.Popen(
        [str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
        + ["--scheduler-file", str(scheduler_file)],
        stdout=subprocess.DEVNULL,
        stderr=open(tmp_path / "scheduler.log", "wb"),  # noqa: SIM115 (the process holds it)
        env=env,
    )
    worker = None
    try:
        deadline = time.monotonic() + 30
        while not scheduler_file.exists() and time.monotonic() < deadline:
            assert scheduler.poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.1)
        assert scheduler_file.exists(), "the scheduler wrote no scheduler file within 30 s"
        address = json.loads(scheduler_file.read_text())["address"]
        worker = subprocess.Popen(
            [str(bin_dir / "dask"), "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"]
            + ["--host", "127.0.0.1"],
            stdout=subprocess.DEVNULL,
            stderr=open(tmp_path / "worker.log", "wb"),  # noqa: SIM115 (the process holds it)
            env=env,
        )
        from dask.distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(1, timeout=30)
            daemonic = client.run(lambda: __import__("multiprocessing").current_process().daemon)
        assert list(daemonic.values()) == [True], "the worker must be daemonic, as Dask's default"
        argv = [COLUMN_4, "--latency", "0", "--drop", "0,0.2", "--seeds", "1", "--quiet"]
        assert main(["sweep", *argv, "--mode", "lockstep", "--cluster", address, "--out", str(tmp_path / "w")]) == 0
        assert main(["sweep", *argv, "--out", str(tmp_path / "i")]) == 0
        capsys.readouterr()
        assert _csv(tmp_path / "w" / "sweep.csv", tmp_path / "w") == _csv(tmp_path / "i" / "sweep.csv", tmp_path / "i")
        assert len(list((tmp_path / "w").glob("*.mcap"))) == 2
    finally:
        if worker is not None:
            _stop(worker)
        _stop(scheduler)
