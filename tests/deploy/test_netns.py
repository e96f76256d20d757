"""Real network faults: every process in its own network namespace, 10 % packet loss by nftables.

Needs root, iproute2 and nftables (.ci/run installs nftables); the namespaces
and links are the test's own, made and removed by the run.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from deploy.netns import NetworkNamespaces
from deploy.runconfig import scenario_params
from deploy.scenario import load_scenario
from deploy.supervisor import run_distributed

pytestmark = [
    pytest.mark.multiprocess,
    pytest.mark.skipif(
        os.geteuid() != 0 or shutil.which("nft") is None or shutil.which("ip") is None,
        reason="needs root, iproute2 and nftables",
    ),
]


def _namespaces() -> set[str]:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return {line.split()[0] for line in listed.splitlines() if line.strip()}


def test_ten_percent_packet_loss_between_namespaces_still_converges(tmp_path: Path) -> None:
    before = _namespaces()
    scenario = load_scenario("fig9-diamond-column")
    # realtime at 2x: lost packets are retransmitted by TCP and arrive late, so the
    # agents really act on older data (in lockstep the loss would only slow the clock)
    result = run_distributed(
        scenario,
        scenario_params(scenario),
        mode="realtime",
        out=tmp_path / "lossy.mcap",
        extra_args={"world": ["--speed", "2"]},
        netns_loss=0.1,
    )
    assert result.summary["collisions"] == 0
    for phase in result.summary["phases"]:
        assert phase["converged"] and phase["on_time"], phase
    assert _namespaces() == before  # the testbed removed its namespaces


def test_the_loss_is_real(tmp_path: Path) -> None:
    """A TCP echo across the bridge sees retransmissions with 30 % loss, none without."""
    script = (
        "import socket,time,sys;s=socket.create_connection((sys.argv[1],int(sys.argv[2])),timeout=20);"
        "t=time.time()\nfor i in range(200):\n s.sendall(b'x'*64);s.recv(64)\n"
        "print(time.time()-t)"
    )
    times = {}
    for loss in (0.0, 0.3):
        with NetworkNamespaces(loss=loss) as bed:
            ns, _ = bed.add_host("client")
            server = __import__("socket").socket()
            server.bind((bed.router_address, 0))
            server.listen(1)
            port = server.getsockname()[1]
            client = subprocess.Popen(
                ["ip", "netns", "exec", ns, "python3", "-c", script, bed.router_address, str(port)],
                stdout=subprocess.PIPE,
                text=True,
            )
            try:
                conn, _ = server.accept()
                conn.settimeout(30)
                for _ in range(200):
                    data = conn.recv(64)
                    conn.sendall(data)
                out, _ = client.communicate(timeout=60)
            finally:
                if client.poll() is None:
                    client.kill()
                server.close()
            times[loss] = float(out.strip())
    assert times[0.3] > 5 * times[0.0] and times[0.3] > 0.2, times  # retransmission timeouts
