"""Deployment files (validated like scenarios) and a run over three hosts in network namespaces.

The namespaces are the run's own (named with the pid), made and removed by it;
every process is stopped by its PID.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from deploy.deployment import DeploymentError, load_deployment
from deploy.runconfig import scenario_params
from deploy.runner import run_scenario
from deploy.scenario import load_scenario
from deploy.supervisor import run_distributed
from recording.reader import read_recording

ROOT = Path(__file__).resolve().parent.parent.parent
EXAMPLE = ROOT / "deploy" / "examples" / "three-hosts-netns.toml"
ROBOTS = [0, 1, 2, 3]
NEEDS_ROOT = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("nft") is None or shutil.which("ip") is None,
    reason="needs root, iproute2 and nftables",
)


def _write(tmp: Path, text: str) -> Path:
    path = tmp / "d.toml"
    path.write_text(text)
    return path


GOOD = """
[deployment]
address = "10.0.0.10"
[[host]]
name = "base"
start = "ssh"
address = "10.0.0.11"
ssh = "robot@10.0.0.11"
world = true
recorder = true
[[host]]
name = "left"
start = "manual"
address = "10.0.0.12"
robots = [0, 1, 2, 3]
"""


def test_the_example_and_a_mixed_file_load() -> None:
    example = load_deployment(EXAMPLE, ROBOTS)
    assert [h.name for h in example.hosts] == ["base", "left", "right"]
    assert example.host_of("world").name == "base" and example.host_of("agent 3").name == "right"


def test_a_mixed_file_loads(tmp_path: Path) -> None:
    deployment = load_deployment(_write(tmp_path, GOOD), ROBOTS)
    assert deployment.host_of("recorder").ssh == "robot@10.0.0.11"
    assert deployment.host_of("agent 2").start == "manual"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("robots = [0, 1, 2, 3]", "robots = [0, 1, 2]"), "no host runs agent 3"),
        (("robots = [0, 1, 2, 3]", "robots = [0, 1, 2, 3, 9]"), "agent 9 is not in the scenario's team"),
        (('start = "manual"', 'start = "telnet"'), "host 'left'.start: 'telnet' is not a start method"),
        (('address = "10.0.0.12"', 'address = "left.example"'), "host 'left'.address: 'left.example' is not an IP"),
        (('address = "10.0.0.12"\n', ""), "host 'left'.address: missing"),
        (('name = "left"', 'name = "Left Host"'), "host 2.name: 'Left Host' is not a host name"),
        (("recorder = true", 'recorder = "yes"'), "host 'base'.recorder: 'yes' is not true or false"),
        (("world = true\n", "world = true\ncolour = 1\n"), "host 'base'.colour: unknown field"),
        (('name = "left"', 'name = "base"'), "host 'base': named twice"),
    ],
)
def test_bad_files_are_refused_with_the_field_and_the_fix(
    tmp_path: Path, change: tuple[str, str], message: str
) -> None:
    text = GOOD.replace(*change, 1)
    assert text != GOOD
    with pytest.raises(DeploymentError) as error:
        load_deployment(_write(tmp_path, text), ROBOTS)
    assert str(error.value).startswith(str(tmp_path / "d.toml")) and message in str(error.value)


def test_the_world_cannot_be_on_a_manual_host(tmp_path: Path) -> None:
    text = GOOD.replace("world = true\n", "").replace("robots = [0, 1, 2, 3]", "robots = [0, 1, 2, 3]\nworld = true")
    with pytest.raises(DeploymentError, match="the world on a manual host"):
        load_deployment(_write(tmp_path, text), ROBOTS)


def test_the_command_line_exits_2_naming_the_file(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD.replace('start = "manual"', 'start = "telnet"'))
    result = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "run", "fig9-diamond-column", "--deploy", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert str(path) in result.stderr and "start" in result.stderr


def _namespaces() -> set[str]:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return {line.split()[0] for line in listed.splitlines() if line.strip()}


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


@NEEDS_ROOT
@pytest.mark.multiprocess
def test_three_hosts_in_namespaces_give_the_in_process_truth(tmp_path: Path) -> None:
    """World and recorder on one host, the robots split over two others, a router per host:
    lockstep fig9 records the in-process truth bit for bit."""
    before = _namespaces()
    scenario = load_scenario("fig9-diamond-column")
    deployment = load_deployment(EXAMPLE, [r.id for r in scenario.robots])
    pids: dict[str, int] = {}
    namespaces: dict[str, str] = {}

    def announce(text: str) -> None:
        found = re.search(r"started (.+?) \(pid (\d+)\)", text)
        if found:
            pids[found.group(1)] = int(found.group(2))

    def progress(tick: int, total: int) -> None:  # every process is up: where is each?
        if tick > 0 and not namespaces:
            namespaces.update({name: os.readlink(f"/proc/{pid}/ns/net") for name, pid in pids.items()})

    result = run_distributed(
        scenario,
        scenario_params(scenario),
        mode="lockstep",
        out=tmp_path / "d.mcap",
        deployment=deployment,
        announce=announce,
        progress=progress,
    )
    reference = run_scenario(scenario, scenario_params(scenario), out=tmp_path / "inprocess.mcap")
    recording = read_recording(tmp_path / "d.mcap")
    assert recording.complete and recording.truths == read_recording(tmp_path / "inprocess.mcap").truths
    assert result.summary["phases"] == reference.summary["phases"]
    by_host = {
        host.name: {namespaces[p] for p in [*host.processes(), f"router {host.name}"]} for host in deployment.hosts
    }
    assert all(len(spaces) == 1 for spaces in by_host.values()), by_host  # a host is one namespace
    assert len(set.union(*by_host.values())) == 3  # three hosts
    assert os.readlink("/proc/self/ns/net") not in set.union(*by_host.values())
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not all(_gone(p) for p in pids.values()):
        time.sleep(0.05)
    assert [name for name, pid in pids.items() if not _gone(pid)] == []
    assert _namespaces() == before  # the run removed its namespaces


@NEEDS_ROOT
@pytest.mark.multiprocess
def test_three_hosts_converge_in_realtime_with_ten_percent_loss(tmp_path: Path) -> None:
    """10 % packet loss (nftables) on every host's link; realtime at 2x."""
    before = _namespaces()
    scenario = load_scenario("fig9-diamond-column")
    deployment = load_deployment(EXAMPLE, [r.id for r in scenario.robots])
    result = run_distributed(
        scenario,
        scenario_params(scenario),
        mode="realtime",
        out=tmp_path / "rt.mcap",
        deployment=deployment,
        netns_loss=0.1,
        extra_args={"world": ["--speed", "2"]},
    )
    assert result.summary["collisions"] == 0
    for phase in result.summary["phases"]:
        assert phase["converged"] and phase["on_time"], phase
    assert _namespaces() == before


@NEEDS_ROOT
@pytest.mark.multiprocess
def test_a_hosts_link_cut_for_3_s_loses_its_robots_and_they_rejoin(tmp_path: Path) -> None:
    """Realtime, nftables drop-all on host "left" (robots 0, the team leader, and 1) for 3 s:
    both are seen gone, the policy acts (robot 2 loses its leader), both reappear when the
    link returns, and nothing is left running."""
    from dataclasses import replace

    import msgspec

    from deploy.netns import NetworkNamespaces
    from recording.reader import RecordedMessage, iter_messages

    before = _namespaces()
    scenario = replace(load_scenario("fig9-diamond-column"), duration_s=60.0)
    deployment = load_deployment(EXAMPLE, [r.id for r in scenario.robots])
    pids: list[int] = []
    cut: dict[str, float] = {}
    with NetworkNamespaces() as bed:

        def progress(tick: int, total: int) -> None:
            now = time.monotonic()
            if "at" not in cut and tick * scenario.dt >= 15.0:
                bed.cut("host-left")
                cut["at"] = now
            elif "at" in cut and "restored" not in cut and now - cut["at"] >= 3.0:
                bed.restore("host-left")
                cut["restored"] = now

        def announce(text: str) -> None:
            found = re.search(r"\(pid (\d+)\)", text)
            if found:
                pids.append(int(found.group(1)))

        run_distributed(
            scenario,
            scenario_params(scenario),
            mode="realtime",
            out=tmp_path / "cut.mcap",
            deployment=deployment,
            testbed=bed,
            progress=progress,
            announce=announce,
            extra_args={"world": ["--speed", "2"]},
        )
    assert "restored" in cut, cut
    events = [
        msgspec.json.decode(m.data)
        for m in iter_messages(tmp_path / "cut.mcap")
        if isinstance(m, RecordedMessage) and m.topic in ("/run/event", "/robot/2/event")
    ]
    texts = [e["text"] for e in events]
    for robot in (0, 1):
        gone = texts.index(f"robot {robot} is gone")
        assert f"robot {robot} appeared" in texts[gone:], texts
    assert any(re.match(r"robot 2: leader \d lost", t) for t in texts), texts  # the policy acts
    truths = read_recording(tmp_path / "cut.mcap").truths
    assert any(not r.alive for t in truths for r in t.robots if r.id in (0, 1))
    assert all(r.alive for r in truths[-1].robots)  # back at the end
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not all(_gone(p) for p in pids):
        time.sleep(0.05)
    assert [p for p in pids if not _gone(p)] == []
    assert _namespaces() == before


@NEEDS_ROOT
@pytest.mark.multiprocess
def test_a_manual_host_gets_its_exact_commands_and_is_waited_for(tmp_path: Path) -> None:
    """World and recorder on a netns host; the robots on a manual host (this machine's
    loopback), whose router and agents this test starts from the printed commands, as a user
    would, and stops by PID."""
    from protocol.transport import free_tcp_endpoint

    port = free_tcp_endpoint().rsplit(":", 1)[1]
    path = tmp_path / "manual.toml"
    path.write_text(f"""
[deployment]
port = {port}
[[host]]
name = "base"
start = "netns"
world = true
recorder = true
[[host]]
name = "hand"
start = "manual"
address = "127.0.0.1"
python = "{sys.executable}"
robots = [0, 1, 2, 3]
""")
    scenario = load_scenario("fig9-diamond-column")
    deployment = load_deployment(path, [r.id for r in scenario.robots])
    started: list[subprocess.Popen[bytes]] = []
    shown: list[str] = []

    def announce(text: str) -> None:
        if "then run\n" in text:
            shown.append(text)
            command = text.split("then run\n", 1)[1].split()
            assert command[0] == sys.executable and "--keys" in command
            started.append(
                subprocess.Popen(
                    command, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
                )
            )

    try:
        result = run_distributed(
            scenario,
            scenario_params(scenario),
            mode="lockstep",
            out=tmp_path / "m.mcap",
            deployment=deployment,
            announce=announce,
        )
    finally:
        for process in started:
            if process.poll() is None:
                process.terminate()
        for process in started:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
    assert len(shown) == 5  # the host's router and its four agents
    assert all("on host hand (127.0.0.1)" in text for text in shown)
    reference = run_scenario(scenario, scenario_params(scenario), out=tmp_path / "inprocess.mcap")
    assert read_recording(tmp_path / "m.mcap").truths == read_recording(tmp_path / "inprocess.mcap").truths
    assert result.summary["phases"] == reference.summary["phases"]


FAKE_SSH = """#!/bin/sh
# a stand-in for ssh on this machine: options, the login, then the remote command, run in $HOME
while [ "${1#-}" != "$1" ]; do [ "$1" = "-o" ] && shift; shift; done
shift  # the login
[ "$1" = "--" ] && shift
cd "$HOME" && exec sh -c "exec $*"
"""
FAKE_SCP = """#!/bin/sh
# a stand-in for scp on this machine: copies SOURCE to LOGIN:DEST under $HOME
while [ "${1#-}" != "$1" ]; do [ "$1" = "-o" ] && shift; shift; done
cp -rp "$1" "$HOME/${2#*:}"
"""


@pytest.mark.multiprocess
def test_an_ssh_host_gets_its_identities_by_scp_and_its_processes_by_ssh(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every process on one ssh host (127.0.0.2, this machine through stand-ins for ssh and
    scp): the identities land owner-only under ~/.formations/<run>/, no key is on any command
    line, and lockstep fig9 records the in-process truth."""
    from protocol.transport import free_tcp_endpoint

    bin_dir, home = tmp_path / "bin", tmp_path / "home"
    bin_dir.mkdir()
    home.mkdir()
    for name, text in (("ssh", FAKE_SSH), ("scp", FAKE_SCP)):
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}:{os.environ['PATH']}")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    port = free_tcp_endpoint().rsplit(":", 1)[1]
    path = tmp_path / "ssh.toml"
    path.write_text(f"""
[deployment]
port = {port}
address = "127.0.0.1"
[[host]]
name = "far"
start = "ssh"
address = "127.0.0.2"
ssh = "robot@127.0.0.2"
python = "{sys.executable}"
world = true
recorder = true
robots = [0, 1, 2, 3]
""")
    scenario = load_scenario("fig9-diamond-column")
    deployment = load_deployment(path, [r.id for r in scenario.robots])
    argvs: list[list[str]] = []

    def announce(text: str) -> None:
        found = re.search(r"\(pid (\d+)\)", text)
        if found:
            argvs.append(Path(f"/proc/{found.group(1)}/cmdline").read_bytes().decode().split("\0"))

    result = run_distributed(
        scenario,
        scenario_params(scenario),
        mode="lockstep",
        out=tmp_path / "s.mcap",
        deployment=deployment,
        announce=announce,
    )
    reference = run_scenario(scenario, scenario_params(scenario), out=tmp_path / "inprocess.mcap")
    assert read_recording(tmp_path / "s.mcap").truths == read_recording(tmp_path / "inprocess.mcap").truths
    assert result.summary["phases"] == reference.summary["phases"]
    runs = list((home / ".formations").iterdir())
    assert len(runs) == 1 and stat.S_IMODE(runs[0].stat().st_mode) == 0o700
    roles = sorted(p.name for p in runs[0].iterdir())
    assert roles == ["recorder", "robot-0", "robot-1", "robot-2", "robot-3", "router-far", "world"]
    assert all(stat.S_IMODE((runs[0] / r / "key.pem").stat().st_mode) == 0o600 for r in roles)
    assert len(argvs) == 7 and all("BEGIN" not in " ".join(a) for a in argvs)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _left(runs[0].name):
        time.sleep(0.05)
    assert _left(runs[0].name) == []  # the host's router too


def _left(run: str) -> list[int]:
    """PIDs of live processes whose command line names ``run``."""
    found = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if run.encode() in (proc / "cmdline").read_bytes() and not _gone(int(proc.name)):
                    found.append(int(proc.name))
            except OSError:
                pass
    return found
