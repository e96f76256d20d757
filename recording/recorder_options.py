"""The options of a recorder, shared by the in-thread ``Recorder`` and the ``RecorderProcess``."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RecorderOptions:
    """How a recorder (``Recorder``, or recording.sidecar's ``RecorderProcess``) writes its file."""

    faults: dict[str, str] | None = None
    """The faults metadata (default: the run configuration's link faults, described)."""
    start_ns: int | None = None
    """The wall clock of sim time 0, in ns since 1970 (default: now)."""
    live_port: int | None = None
    """Also serve the Foxglove channels live on this port (recorder.LiveView)."""
    claimed: bool = False
    """The file exists, created empty for this run (recording.paths.claim); else it is created
    here, and a file that exists is an error."""
