"""``formations report`` and ``formations render``: a recorded run measured, and drawn."""

from __future__ import annotations

import argparse
import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from deploy import api
from deploy.commands import EXIT_INCOMPLETE, EXIT_OK
from deploy.summary import render_text
from recording.reader import RecordingError


def add_parsers(sub: Any) -> None:
    rep = sub.add_parser(
        "report",
        help="the measures of a recorded run, from the MCAP alone",
        description="Recompute a run's measures from its recording (also a recording cut off by a crash).",
    )
    rep.add_argument("recording", type=Path, metavar="RUN.mcap")
    rep.add_argument("--json", action="store_true", help="one JSON object, as `run --json`")

    ren = sub.add_parser(
        "render",
        help="pictures of a recorded run in the paper's style",
        description="Snapshot panels (Fig. 6), heading-dynamics plots (Fig. 7) "
        "and the formation error over time, as PNG files.",
    )
    ren.add_argument("recording", type=Path, metavar="RUN.mcap")
    ren.add_argument("--out", type=Path, metavar="DIR", help="output folder (default: next to the file)")
    rep.set_defaults(handler=report_command)
    ren.set_defaults(handler=render_command)


@contextlib.contextmanager
def _foreign_recording(path: Path, what: str) -> Iterator[None]:
    """A recording the reader opened but whose records are not this project's: a RecordingError."""
    try:
        yield
    except RecordingError:
        raise
    except (ValueError, IndexError, KeyError, TypeError) as error:
        raise RecordingError(
            f"{path}: cannot {what} this recording ({error!r}); give a recording made by `formations run`"
        ) from None


def report_command(args: argparse.Namespace) -> int:
    with _foreign_recording(args.recording, "measure"):
        summary = api.open(args.recording).summary
    print(json.dumps(summary) if args.json else render_text(summary))
    return EXIT_OK if summary.get("complete") else EXIT_INCOMPLETE


def render_command(args: argparse.Namespace) -> int:
    from recording.render import render

    out = args.out or args.recording.with_suffix("")
    with _foreign_recording(args.recording, "draw"):
        written = render(args.recording, out)
    for path in written:
        print(path)
    return 0
