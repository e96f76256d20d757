"""``formations report``: the measures of a run recomputed from its recording alone."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgspec

from deploy.summary import link_totals, summarize
from recording.metrics import PhaseSpec
from recording.reader import Recording, RecordingError, read_recording


def report(path: str | Path) -> dict[str, Any]:
    """The same JSON shape as ``formations run --json``, from the file only."""
    recording: Recording = read_recording(path)
    config = recording.config
    run = recording.metadata.get("run", {})
    try:
        phases = msgspec.json.decode(run["phases"], type=list[PhaseSpec])
    except (KeyError, msgspec.DecodeError) as error:
        raise RecordingError(f"{path}: no phases in the run metadata ({error})") from None
    first, last = recording.publish_span_ns
    summary = summarize(
        recording.poses(), recording.contacts(), phases, [r.radius for r in config.robots],
        config.dt, alive=recording.alive(),
        reattach=bool(config.params.get("reattach_on_leader_loss", True)),
        scenario=config.scenario, mode=run.get("mode", "?"),
        **({"topology": run["topology"]} if "topology" in run else {}), seed=config.seed,
        paper_literal=run.get("paper_literal") == "true", wall_s=round((last - first) / 1e9, 4))
    summary["links"] = link_totals(list(recording.last_diag.values()))
    summary["recording"] = str(path)
    summary["complete"] = recording.complete
    return summary
