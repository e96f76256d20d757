"""Issue 10's forged end, for real: a `run/control` end published mid-run stops the recorder;
the summary says the run is incomplete (the gap, from the cut to the duration), and `formations
report` exits 3."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from deploy.cli import main
from deploy.runconfig import scenario_params
from deploy.scenario import Override, load_scenario
from deploy.summary import GAP_ENDED_EARLY
from deploy.supervisor import run_distributed
from protocol.codec import decode, encode
from protocol.keys import Keys
from protocol.messages import Control, WorldTick
from protocol.transport import free_tcp_endpoint, zenoh_config
from protocol.zenoh_bus import ZenohBus

pytestmark = pytest.mark.multiprocess
FORGE_AT = 200


def test_a_forged_end_makes_the_run_incomplete(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = load_scenario("fig9-diamond-column", [Override("scenario.duration_s", 30.0, "test")])
    endpoint = free_tcp_endpoint()
    router = ZenohBus(zenoh_config("router", listen=[endpoint]))
    keys = Keys(f"{scenario.name}-{scenario.seed}-{os.getpid()}".replace(".", "_"))  # the supervisor's run
    reached = threading.Event()
    router.subscribe(
        keys.tick(), lambda key, payload: reached.set() if decode(payload, WorldTick).tick >= FORGE_AT else None
    )
    stop = threading.Event()

    def forge() -> None:
        if reached.wait(120) and not stop.is_set():
            router.publish(keys.control(), encode(Control(action="end", tick=FORGE_AT)))

    forger = threading.Thread(target=forge, daemon=True)
    forger.start()
    out = tmp_path / "forged.mcap"
    try:
        # insecure, so that the forger gets in: the summary's honesty is under test here (a secure
        # run admits no forger at all: tests/security/test_attacks.py)
        result = run_distributed(
            scenario,
            scenario_params(scenario),
            mode="lockstep",
            out=out,
            connect=[endpoint],
            topology="router",
            secure=False,
        )
    finally:
        stop.set()
        reached.set()
        forger.join(5)
        router.close()
    summary = result.summary
    assert summary["complete"] is False and summary["converged"] is False
    assert summary["recording_finished"] is True
    (gap,) = summary["gaps"]
    assert gap["why"] == GAP_ENDED_EARLY and gap["to_tick"] == scenario.ticks
    assert FORGE_AT <= gap["from_tick"] < scenario.ticks
    assert main(["report", str(out)]) == 3
    assert "INCOMPLETE" in capsys.readouterr().out
