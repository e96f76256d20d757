"""One OS process per robot over Zenoh (loopback only): the distributed runtime.

Every process a test starts is stopped by the supervisor or by the test, by PID.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import msgspec
import numpy as np
import pytest

from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from deploy.supervisor import run_distributed
from protocol.keys import Keys
from protocol.messages import Diag
from protocol.transport import free_tcp_endpoint, zenoh_config
from protocol.zenoh_bus import ZenohBus
from recording.reader import RecordedMessage, iter_messages, read_recording
from tests.deploy.test_scenarios import PAPER

pytestmark = pytest.mark.multiprocess
CASES = Path(__file__).parent.parent / "cases"


def _scenario(name: str, duration_s: float | None = None):  # type: ignore[no-untyped-def]
    path = CASES / f"{name}.toml"
    scenario = load_scenario(str(path) if path.is_file() else name)
    return replace(scenario, duration_s=duration_s) if duration_s else scenario


def _diags(path: Path) -> list[Diag]:
    decoder = msgspec.json.Decoder(Diag)
    return [
        decoder.decode(m.data)
        for m in iter_messages(path)
        if isinstance(m, RecordedMessage) and m.topic.endswith("/diag")
    ]


def _wire(path: Path, kinds: tuple[str, ...]) -> dict[str, list[bytes]]:
    """The recorded messages on ``/robot/<id>/<kind>``, per topic in log-time order."""
    found: dict[str, list[tuple[int, bytes]]] = {}
    for m in iter_messages(path):
        if isinstance(m, RecordedMessage) and m.topic.rsplit("/", 1)[-1] in kinds:
            found.setdefault(m.topic, []).append((m.log_time, m.data))
    return {topic: [data for _, data in sorted(items)] for topic, items in found.items()}


@pytest.mark.parametrize("name", PAPER)
def test_lockstep_truth_is_identical_to_inprocess(name: str, tmp_path: Path) -> None:
    scenario = _scenario(name)
    params = scenario_params(scenario)
    reference = run_scenario(scenario, params, out=tmp_path / "inprocess.mcap")
    distributed = run_distributed(scenario, params, mode="lockstep", out=tmp_path / "lockstep.mcap")
    a = read_recording(tmp_path / "inprocess.mcap")
    b = read_recording(tmp_path / "lockstep.mcap")
    assert b.complete and len(b.truths) == scenario.ticks + 1
    assert a.truths == b.truths  # every pose and contact of every tick, bit for bit
    # and every sense, state and command of every robot and tick (the senses and the commands
    # reach the recorder inside the world's truth)
    wire = _wire(tmp_path / "lockstep.mcap", ("sense", "state", "cmd"))
    assert wire == _wire(tmp_path / "inprocess.mcap", ("sense", "state", "cmd"))
    assert len(wire) == 3 * len(scenario.robots)
    assert all(len(messages) == scenario.ticks + 1 for messages in wire.values())
    assert distributed.summary["phases"] == reference.summary["phases"]
    assert distributed.summary["processes"] == len(scenario.robots) + 2


@pytest.mark.parametrize("name", ["fig6-line", "fig9-diamond-column"])
def test_realtime_converges(name: str, tmp_path: Path) -> None:
    """Realtime at 4x the paper's clock (80 Hz): each phase within 0.1 D held 5 s, the
    deadline loosened by 20 % (agents act on the freshest data, one tick may be lost)."""
    scenario = _scenario(name)
    result = run_distributed(
        scenario,
        scenario_params(scenario),
        mode="realtime",
        out=tmp_path / "rt.mcap",
        extra_args={"world": ["--speed", "4"]},
    )
    assert result.summary["collisions"] == 0
    for phase in [p for p in result.summary["phases"] if p["counts"]]:  # (fig6's corridors: not judged)
        assert phase["converged"], phase
        assert phase["settling_s"] <= 1.2 * phase["deadline_s"], phase


@pytest.mark.parametrize("topology", ["router", "peer"])
def test_a_16_robot_team_is_recorded_whole_over_either_topology(topology: str, tmp_path: Path) -> None:
    """Every tick's truth (16 senses and commands: over zenoh's 3 KB shared-memory threshold)
    and every robot's last diagnostic reach the file; no lockstep tick times out. As peers,
    the mesh is configured (each pair linked once, before any process goes live)."""
    scenario = _scenario("column-16")
    out = tmp_path / f"{topology}.mcap"
    result = run_distributed(scenario, scenario_params(scenario), mode="lockstep", out=out, topology=topology)
    recording = read_recording(out)
    assert [t.tick for t in recording.truths] == list(range(scenario.ticks + 1))
    assert {d.robot for d in _diags(out) if d.tick == scenario.ticks} == {r.id for r in scenario.robots}
    end = [
        msgspec.json.decode(m.data)
        for m in iter_messages(out)
        if isinstance(m, RecordedMessage) and m.topic == "/run/control"
    ]
    assert [c["timeouts"] for c in end if c["action"] == "end"] == [0]
    reference = run_scenario(scenario, scenario_params(scenario), out=tmp_path / "inprocess.mcap")
    assert read_recording(tmp_path / "inprocess.mcap").truths == recording.truths
    assert result.summary["phases"] == reference.summary["phases"]


def test_what_an_agent_receives_per_tick_does_not_grow_with_the_team(tmp_path: Path) -> None:
    per_tick = {}
    for n in (4, 16):
        scenario = _scenario(f"column-{n}")
        out = tmp_path / f"column-{n}.mcap"
        run_distributed(scenario, scenario_params(scenario), mode="lockstep", out=out)
        diags = sorted((d for d in _diags(out) if d.robot == 2), key=lambda d: d.tick)
        # diagnostics come every diag_period_s: messages received per tick between two of them
        steps = np.diff([d.messages for d in diags]) / np.diff([d.tick for d in diags])
        per_tick[n] = set(steps[5:].tolist())
    # its own sense and its leader's state, every tick, whatever the team's size
    assert per_tick[4] == per_tick[16] == {2}


def test_malformed_payloads_are_counted_and_ignored(tmp_path: Path) -> None:
    """On an insecure run, whose router lets anyone publish (a secure run admits no injector
    at all: tests/security/test_attacks.py)."""
    endpoint = free_tcp_endpoint()
    router = ZenohBus(zenoh_config("router", listen=[endpoint]))
    injector = ZenohBus(zenoh_config("client", connect=[endpoint]))
    scenario = _scenario("fig9-diamond-column")
    keys = Keys(f"{scenario.name}-{scenario.seed}-{os.getpid()}")
    stop = threading.Event()
    sent = {"n": 0}

    def inject() -> None:
        while not stop.wait(0.05) and sent["n"] < 400:
            for key in (keys.sense(1), keys.state(0), keys.cmd(2), keys.team_command()):
                injector.publish(key, b"\xc1 not msgpack")
                sent["n"] += 1

    thread = threading.Thread(target=inject, daemon=True)
    thread.start()
    try:
        result = run_distributed(
            scenario,
            scenario_params(scenario),
            mode="lockstep",
            out=tmp_path / "bad.mcap",
            connect=[endpoint],
            secure=False,
        )
    finally:
        stop.set()
        thread.join(5)
        injector.close()
        router.close()
    assert sent["n"] > 0
    recording = read_recording(tmp_path / "bad.mcap")
    assert recording.truths[-1].malformed > 0  # the world counted the bad cmds
    diags = _diags(tmp_path / "bad.mcap")
    assert max(d.malformed for d in diags if d.robot == 1) > 0  # bad senses and leader states
    for phase in result.summary["phases"]:
        assert phase["converged"] and phase["on_time"], phase


def _pids(stderr: str) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"started (.+?) \(pid (\d+)\)", stderr)}


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def _wait_gone(pids: list[int], timeout_s: float = 10.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        left = [p for p in pids if not _gone(p)]
        if not left:
            return []
        time.sleep(0.05)
    return [p for p in pids if not _gone(p)]


def _formations(*args: str) -> list[str]:
    return [sys.executable, "-m", "deploy.cli", *args]


def test_a_child_with_a_bad_argument_fails_the_run(tmp_path: Path) -> None:
    result = subprocess.run(
        _formations(
            "run", "fig9-diamond-column", "--duration", "5", "--out", str(tmp_path / "x.mcap"), "--agent-arg=--bogus"
        ),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode != 0
    assert "agent" in result.stderr and "unrecognized arguments: --bogus" in result.stderr
    pids = _pids(result.stderr)
    assert pids, result.stderr
    assert _wait_gone(list(pids.values())) == []


def test_no_process_outlives_a_killed_supervisor(tmp_path: Path) -> None:
    supervisor = subprocess.Popen(
        _formations("run", "fig9-diamond-column", "--out", str(tmp_path / "k.mcap")),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen = ""
    try:
        deadline = time.monotonic() + 60
        assert supervisor.stderr is not None
        while "started world" not in seen and time.monotonic() < deadline:
            line = supervisor.stderr.readline()
            if not line:
                break
            seen += line
        assert "started world" in seen, seen
        time.sleep(1.0)  # mid-run
        children = list(_pids(seen).values())
        assert len(children) == 6 and all(not _gone(p) for p in children)
    finally:
        supervisor.send_signal(signal.SIGKILL)
        supervisor.wait(10)
    assert _wait_gone(children) == [], "children survived their supervisor"


def test_the_auto_topology_is_a_mesh_for_small_teams_and_a_router_for_large() -> None:
    from deploy.supervisor import PEER_MAX_ROBOTS, resolve_topology

    assert resolve_topology("auto", 6, netns=False) == "peer"
    assert resolve_topology("auto", PEER_MAX_ROBOTS, netns=False) == "peer"
    assert resolve_topology("auto", PEER_MAX_ROBOTS + 1, netns=False) == "router"
    assert resolve_topology("peer", 64, netns=False) == "peer"
    assert resolve_topology("auto", 6, netns=True) == "router"  # the router on the bridge
    assert resolve_topology("auto", 4, netns=False, process_faults=True) == "router"
    with pytest.raises(ValueError, match="topology must be"):
        resolve_topology("mesh", 6, netns=False)
