"""``formations ctl`` against a secure run: works with the supervisor's credentials, refused without."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import formations
from recording.reader import read_recording
from tests.deploy.test_faults import _events

FORMATIONS = [sys.executable, "-m", "deploy.cli"]


def _ctl(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*FORMATIONS, "ctl", *argv], capture_output=True, text=True, timeout=120)


REFUSAL_BOUND_S = 8.0
"""A refused ctl ends within this (its session's connect timeout is 3 s; the rest is start-up)."""


def _refused(*argv: str) -> str:
    """Run a ctl that must be refused: exit status 2, within REFUSAL_BOUND_S; its message."""
    started = time.monotonic()
    done = _ctl(*argv)
    took = time.monotonic() - started
    assert done.returncode == 2 and done.stderr.startswith("formations: ctl: "), (done.returncode, done.stderr)
    assert took < REFUSAL_BOUND_S, f"ctl {' '.join(argv)} took {took:.1f} s to be refused: {done.stderr}"
    assert "Traceback" not in done.stderr
    return done.stderr


@pytest.mark.multiprocess
def test_ctl_acts_with_the_runs_credentials_and_is_refused_without(tmp_path: Path) -> None:
    scenario = formations.load(
        "fig9-diamond-column", duration_s=3.0, start_formation="column", phases=[{"at_s": 0, "formation": "column"}]
    )
    out = tmp_path / "run.mcap"
    with formations.start(scenario, mode="lockstep", out=out) as run:
        run.step(20)
        state_file = tmp_path / "run.mcap.run.json"
        state = json.loads(state_file.read_text())
        assert state_file.stat().st_mode & 0o077 == 0 and Path(state["keys"]).name == "ctl"
        done = _ctl(str(out), "kill", "1")
        assert (done.returncode, done.stdout.strip()) == (0, "kill robot 1: at t = 1 s"), done.stderr
        done = _ctl(str(state_file), "switch", "line", "--robots", "0,2,3")
        assert (done.returncode, done.stdout.strip()) == (0, "switch to line: at t = 1.05 s"), done.stderr
        assert _ctl(str(out), "status").stdout.strip() == "tick 20 (t = 1 s)"
        done = _ctl(str(out), "link", "2", "3", "--drop", "1", "--until", "2")
        assert (done.returncode, done.stdout.strip()) == (0, "link fault robot 2 -> robot 3: at t = 1.05 s"), (
            done.stderr
        )
        done = _ctl(str(out), "link", "0", "2", "--restore")
        assert done.returncode == 2 and "no link fault on robot 0 -> robot 2" in done.stderr, done.stderr
        refused = _ctl(str(out), "kill", "9")
        assert refused.returncode == 2 and "no robot 9" in refused.stderr
        # refusals come in a few seconds, with exit status 2 and what is wrong
        robot = Path(state["keys"]).parent / "robot-2"
        denied = _refused(str(out), "--keys", str(robot), "kill", "2")
        assert "the identity is 'robot-2', not 'ctl'" in denied
        bare = tmp_path / "bare.run.json"  # no identity at all for a secure run
        bare.write_text(json.dumps({**state, "keys": None}))
        assert "is secure (mutual TLS): ctl needs an identity" in _refused(str(bare), "kill", "2")
        other = tmp_path / "other"  # a ctl identity of another CA
        subprocess.run([*FORMATIONS, "keys", "init", str(other)], check=True, capture_output=True)
        issue = ["keys", "issue", str(other), "ctl", "--out", str(tmp_path / "ctl"), "--run", state["run"]]
        subprocess.run([*FORMATIONS, *issue, "--robots", "0,1,2,3"], check=True, capture_output=True)
        foreign = _refused(str(out), "--keys", str(tmp_path / "ctl"), "kill", "2")
        assert "its CA is not run" in foreign
        # the same foreign identity, with nothing to compare its CA to: the run's TLS refuses it
        refused = _refused(str(bare), "--keys", str(tmp_path / "ctl"), "kill", "2")
        assert "cannot reach the run at tls/" in refused and "TLS refused these credentials" in refused
        run.step(5)
    assert not state_file.exists()  # the state file goes with the run
    final = read_recording(out)
    alive = {r.id: r.alive for r in final.truths[-1].robots}
    assert alive == {0: True, 1: False, 2: True, 3: True}  # robot 2 was never killed
    assert final.architectures[-1].formation == "line"
    texts = [text for _, _, text in _events(out)]
    assert any("live: kill robot 1" in t for t in texts) and not any("kill robot 2" in t for t in texts)
    assert any("live: link fault robot 2 -> robot 3, 1.05 s to 2 s: drop=1" in t for t in texts), texts
    assert _ctl(str(out), "status").returncode == 2  # the run is over: no state file


def test_ctl_names_a_missing_run(tmp_path: Path) -> None:
    done = _ctl(str(tmp_path / "none.mcap"), "kill", "0")
    assert done.returncode == 2 and "no running run" in done.stderr
    shutil.rmtree(tmp_path)


@pytest.mark.multiprocess
def test_ctl_acts_on_a_run_of_the_command_line(tmp_path: Path) -> None:
    """A realtime run of the command line (its spare ids by default): ctl switches it, refuses
    --at, adds a robot; the run is long enough for any ctl start-up (a ctl is a whole Python
    process: 4 s of wall under load) and is ended by Ctrl-C once the actions are answered."""
    out = tmp_path / "cli.mcap"
    argv = [*FORMATIONS, "run", "fig6-line", "--mode", "realtime", "--speed", "2", "--duration", "3000"]
    run = subprocess.Popen(
        [*argv, "--quiet", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        state = tmp_path / "cli.mcap.run.json"
        for _ in range(600):
            if state.exists() or run.poll() is not None:
                break
            time.sleep(0.05)
        assert state.exists(), run.communicate(timeout=60)
        done = _ctl(str(out), "switch", "column")
        assert done.returncode == 0 and done.stdout.startswith("switch to column: at t = "), done.stderr
        held = _ctl(str(out), "--at", "7", "kill", "0")  # a realtime clock does not hold
        assert held.returncode == 2 and "--at: for lockstep runs" in held.stderr, held.stderr
        added = _ctl(str(out), "add", "-2.5", "5")
        assert added.returncode == 0 and added.stdout.startswith("add robot 4 at (-2.5, 5): at t = "), added.stderr
        assert run.poll() is None, run.communicate()  # every answer came while the run went on
        run.send_signal(signal.SIGINT)
        stdout, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
    assert run.returncode == 130 and "interrupted; the recording was finished" in stderr, stderr
    recording = read_recording(out)
    assert "column" in [r.formation for r in recording.architectures]
    joined = next(t for t in recording.truths if len(t.robots) == 5).robots[4]
    assert (joined.id, joined.x, joined.y) == (4, -2.5, 5.0)


def _free_running_with_ctl_at(out: Path) -> tuple[str, str, str, str]:
    """A free-running lockstep run of the command line, with a kill, a switch and an add from ctl at
    stated times (both asked at once, before the run gets there), then one already past."""
    argv = [*FORMATIONS, "run", "fig9-diamond-column", "--mode", "lockstep", "--duration", "120", "--quiet"]
    run = subprocess.Popen([*argv, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    asks: list[subprocess.Popen[str]] = []
    try:
        state = out.with_name(out.name + ".run.json")
        for _ in range(1200):
            if state.exists() or run.poll() is not None:
                break
            time.sleep(0.05)
        assert state.exists(), run.communicate(timeout=60)
        for action in (
            ["--at", "60", "kill", "0"],
            ["--at", "80", "switch", "line", "--robots", "1,3,2,0"],
            ["--at", "40", "add", "-4", "8"],  # a spare id of the command line's run
        ):
            asks.append(
                subprocess.Popen(
                    [*FORMATIONS, "ctl", str(out), *action], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
                )
            )
        answers = [ask.communicate(timeout=120) for ask in asks]
        for ask, (stdout, stderr) in zip(asks, answers, strict=True):
            assert ask.returncode == 0, (stdout, stderr)
        late = _ctl(str(out), "--at", "0.5", "kill", "1")
        stdout, stderr = run.communicate(timeout=300)
    finally:
        for process in [*asks, run]:
            if process.poll() is None:
                process.kill()
                process.wait()
    assert run.returncode == 0, (stdout, stderr)
    assert late.returncode == 2 and "t = 0.5 s is past: the run is at t = " in late.stderr, late.stderr
    return answers[0][0].strip(), answers[1][0].strip(), answers[2][0].strip(), late.stderr


@pytest.mark.multiprocess
def test_ctl_at_a_stated_time_gives_the_same_truth_in_every_free_running_run(tmp_path: Path) -> None:
    first = _free_running_with_ctl_at(tmp_path / "a.mcap")
    second = _free_running_with_ctl_at(tmp_path / "b.mcap")
    assert (
        first[:3]
        == second[:3]
        == (
            "kill robot 0: at t = 60 s",
            "switch to line: at t = 80.05 s",
            "add robot 4 at (-4, 8): at t = 40 s",
        )
    )
    a, b = read_recording(tmp_path / "a.mcap"), read_recording(tmp_path / "b.mcap")
    assert len(a.truths) == 2401 and a.truths == b.truths  # bit for bit
    assert [len(a.truths[k].robots) for k in (799, 800)] == [4, 5]  # robot 4 from the hold at 40 s on
    assert a.truths[800].robots[4].v == 0.0 and a.truths[-1].robots[4].alive
    assert a.truths[1199].robots[0].alive and not a.truths[1200].robots[0].alive  # dead from tick 1200 on
    switch = a.architectures[-1]
    assert switch.formation == "line" and switch.t == pytest.approx(80.05)
    # the switch names robots 1, 3, 2, 0: robot 4, added at 40 s behind robot 3, keeps its relation
    assert {r.id: r.leader for r in switch.robots} == {1: None, 3: 1, 2: 3, 0: 2, 4: 3}
