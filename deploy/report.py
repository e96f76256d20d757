"""``formations report``: the measures of a run recomputed from its recording alone."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from deploy.summary import link_totals, summarize, timeline
from recording.metrics import PhaseSpec
from recording.reader import Recording, RecordingError, read_recording


def report(path: str | Path) -> dict[str, Any]:
    """The same JSON shape as ``formations run --json``, from the file only."""
    recording: Recording = read_recording(path)
    config = recording.config
    run = recording.metadata.get("run", {})
    try:
        phases = msgspec.json.decode(run["phases"], type=list[PhaseSpec])
    except (KeyError, TypeError, msgspec.DecodeError) as error:
        raise RecordingError(f"{path}: no phases in the run metadata ({error})") from None
    first, last = recording.wall_span_ns
    n = len(config.robots)
    line = timeline(
        recording.ticks(),
        recording.poses(),
        recording.contacts(),
        n,
        config.dt,
        config.ticks or None,
        recording.complete,
        recording.alive(),
        recording.world_last_tick,
    )
    alive_at_end = line.alive[-1] if line.alive is not None and len(line.alive) else np.ones(n, bool)
    applied = [
        recording.last_diag[i].command if i in recording.last_diag and alive_at_end[i] else None for i in range(n)
    ]
    summary = summarize(
        line.poses,
        line.contacts,
        phases,
        [r.radius for r in config.robots],
        config.dt,
        alive=line.alive,
        gaps=line.gaps,
        applied=applied,
        reattach=bool(config.params.get("reattach_on_leader_loss", True)),
        scenario=config.scenario,
        mode=run.get("mode", "?"),
        **({"topology": run["topology"]} if "topology" in run else {}),
        seed=config.seed,
        paper_literal=run.get("paper_literal") == "true",
        wall_s=round((last - first) / 1e9, 4),
    )
    summary["links"] = link_totals(list(recording.last_diag.values()))
    summary["recording"] = str(path)
    summary["recording_finished"] = recording.complete
    return summary
