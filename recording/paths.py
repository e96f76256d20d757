"""Where a recording goes: every file is created exclusively, so two runs never write one file."""

from __future__ import annotations

import os
from pathlib import Path

from recording.reader import RecordingError

MAX_SUFFIX = 10_000


def claim(path: Path, *, suffix_if_taken: bool) -> Path:
    """Create ``path`` empty, exclusively (O_EXCL), and return it.

    A ``path`` that exists is never overwritten: with ``suffix_if_taken`` (a default
    name) the first free ``<stem>-2<suffix>``, ``<stem>-3<suffix>``, ... is claimed
    instead; without it (a name the user gave) it is a RecordingError.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    candidates = [path] + (
        [path.with_name(f"{path.stem}-{k}{path.suffix}") for k in range(2, MAX_SUFFIX)] if suffix_if_taken else []
    )
    for candidate in candidates:
        try:
            os.close(os.open(candidate, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        except FileExistsError:
            continue
        except OSError as error:
            raise RecordingError(f"cannot create the recording {candidate}: {error.strerror}") from None
        return candidate
    if not suffix_if_taken:
        raise RecordingError(f"{path} exists: give --out a new file name, or remove the file")
    raise RecordingError(f"{path} and {MAX_SUFFIX - 2} suffixed names exist: clean up {path.parent}")
