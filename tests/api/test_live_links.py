"""Live link faults (``run.set_link``, ``run.restore_link``): equal to [[fault]] tables with the
same window in the scenario file, bit for bit, in lockstep and in-process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import formations
from recording.reader import RecordedMessage, iter_messages, read_recording
from tests.deploy.test_faults import _events

COLUMN = [{"at_s": 0, "formation": "column", "converge_within_s": 30}]


def _column(duration_s: float = 7.0) -> formations.Scenario:
    return formations.load("fig9-diamond-column", duration_s=duration_s, start_formation="column", phases=COLUMN)


def _drive(run: formations.LiveRun | formations.InProcessLiveRun) -> list[float]:
    """Cut 0 -> 1 at the hold before tick 40, restore it at 80 and delay every link into 3."""
    run.step(40)
    cut = run.set_link(0, 1, drop=1.0)
    run.wait_until(4.0)
    restored = run.restore_link(0, 1)
    delayed = run.set_link("*", 3, latency=3)
    with pytest.raises(formations.SupervisorError, match="no link fault on robot 2 -> robot 1"):
        run.restore_link(2, 1)
    with pytest.raises(formations.SupervisorError, match="probability"):
        run.set_link(0, 1, drop=2.0)
    return [cut, restored, delayed]


LINK_COUNTERS = ("dropped", "delayed", "duplicated", "reordered", "leader_losses")
"""The fault model's counts (``received`` counts physical arrivals: in a distributed run a
message the model does not wait for may come in before the last tick's diagnostics or after)."""


def _counters(path: Path) -> dict[int, dict[str, int]]:
    """Each robot's last recorded link counters."""
    out: dict[int, dict[str, int]] = {}
    for m in iter_messages(path):
        if isinstance(m, RecordedMessage) and m.topic.endswith("/diag"):
            diag = json.loads(m.data)
            out[diag["robot"]] = {k: diag.get(k, 0) for k in LINK_COUNTERS}
    return out


@pytest.mark.multiprocess
def test_live_link_faults_equal_the_same_fault_tables_in_the_file(tmp_path: Path) -> None:
    scenario = _column()
    times = {}
    for mode in ("lockstep", "inprocess"):
        with formations.start(scenario, mode=mode, out=tmp_path / f"live-{mode}.mcap") as run:
            times[mode] = _drive(run)
    assert times["lockstep"] == times["inprocess"] == [2.05, 4.05, 4.05]
    cut, restored, delayed = times["lockstep"]
    scheduled = scenario.with_(
        faults=[
            {"sender": 0, "receiver": 1, "drop": 1.0, "from_s": cut, "until_s": restored},
            {"sender": "*", "receiver": 3, "latency": 3, "from_s": delayed},
        ]
    )
    formations.run(scheduled, mode="lockstep", out=tmp_path / "file-lockstep.mcap")
    formations.run(scheduled, mode="inprocess", out=tmp_path / "file-inprocess.mcap")
    truths = {p.stem: read_recording(p).truths for p in tmp_path.glob("*.mcap")}
    assert len(truths["live-lockstep"]) == scenario.ticks + 1
    assert truths["live-lockstep"] == truths["file-lockstep"]  # bit for bit
    assert truths["live-inprocess"] == truths["file-inprocess"] == truths["file-lockstep"]
    untouched = formations.run(scenario, mode="inprocess", record=False)
    assert (untouched.poses != formations.open(tmp_path / "live-lockstep.mcap").poses).any()  # the faults acted
    for name in ("live-lockstep", "live-inprocess"):
        counters = _counters(tmp_path / f"{name}.mcap")
        assert counters == _counters(tmp_path / f"file-{name.split('-')[1]}.mcap"), name  # the links saw the same
        assert counters[1]["dropped"] == 40 and counters[1]["leader_losses"] >= 1, counters[1]  # 41..80 cut
        assert counters[3]["delayed"] > 0 and counters[2]["dropped"] == counters[2]["delayed"] == 0
        texts = [text for _, _, text in _events(tmp_path / f"{name}.mcap")]
        assert any("live: link fault robot 0 -> robot 1, 2.05 s to end: drop=1" in t for t in texts), texts
        assert any("live: link robot 0 -> robot 1 restored at t = 4.05 s" in t for t in texts), texts
        recorded = [
            json.loads(m.data)
            for m in iter_messages(tmp_path / f"{name}.mcap")
            if isinstance(m, RecordedMessage) and m.topic == "/team/link"
        ]
        assert [(c["seq"], c["tick"], len(c["faults"])) for c in recorded] == [(1, 41, 1), (2, 81, 1), (3, 81, 2)]
