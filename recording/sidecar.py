"""The recorder of an in-process run, in a child process fed through a pipe.

The run's loop only frames each message's key and payload and writes them to
the pipe (8 us a tick with 6 robots); decoding, transcoding, the 3D scene and
the MCAP file (recording/recorder.py) run in the child, on another core. The
pipe keeps the messages in order, so the file is the one an in-thread recorder
would write.

The run sends what it has buffered once every sim second, right after the
world's truth of the tick at which the child flushes the file (so what the
child has received is on disk after its flush), and whenever ``BUFFER_BYTES``
are waiting; the pipe is enlarged to ``PIPE_BYTES`` so that a second of a large
team fits without blocking. A child that falls behind by a full pipe holds the
run back: nothing is dropped. The child runs ``CHILD_NICE`` below the run's CPU
priority, so that on a busy machine the run's loop goes first and the child
catches up in its gaps; the pipe bounds how far behind it may fall.

Crash safety: the child finishes the file when the pipe closes, which is at the
end of the run and also when the run's process dies, even by SIGKILL: what is
lost then is the run's buffer, at most the last sim second. The child runs in
its own session, so a terminal's Ctrl-C reaches the run only, which then closes
the pipe. A child killed itself leaves a file cut at its last flush (one sim
second of what it had received), readable like any cut recording.

Usage (internal): ``python -m recording.sidecar`` reads a JSON header line, then
frames of ``<key length u32><payload length u32><key><payload>`` until EOF.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
import subprocess
import sys
from pathlib import Path
from typing import IO

import msgspec

from protocol.keys import Keys
from protocol.messages import RunConfig
from recording.reader import RecordingError
from recording.recorder_options import RecorderOptions

FRAME = struct.Struct("<II")
BUFFER_BYTES = 512 * 1024
"""The run writes to the pipe every sim second, or sooner when this much is buffered."""
PIPE_BYTES = 1024 * 1024
"""The pipe's capacity, if the system allows it (Linux's default limit for a user)."""
READY = b"ready\n"
EXIT_TIMEOUT_S = 120.0
CHILD_NICE = 10
"""The child's CPU priority below the run's (os.nice): on a busy machine the run's loop goes
first and the child catches up in its gaps, the pipe bounding how far it may fall behind."""


class Header(msgspec.Struct, frozen=True, kw_only=True):
    """What the child needs to open the recording (the Recorder's arguments)."""

    path: str
    run: str
    config: RunConfig
    options: RecorderOptions
    nice: int = 0


class RecorderProcess:
    """A Recorder in a child process, with the same arguments, ``on_message`` and ``close``;
    ``nice``: how much lower the child's CPU priority is than the run's (os.nice)."""

    def __init__(
        self,
        path: str | Path,
        keys: Keys,
        config: RunConfig,
        options: RecorderOptions | None = None,
        nice: int = CHILD_NICE,
    ) -> None:
        self.path = Path(path)
        header = Header(
            path=str(self.path), run=keys.run, config=config, options=options or RecorderOptions(), nice=nice
        )
        self.process = subprocess.Popen(
            [sys.executable, "-m", "recording.sidecar"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            start_new_session=True,
        )
        if self.process.stdin is None or self.process.stdout is None:
            raise RecordingError(f"the recorder process of {self.path} has no pipes")
        self._pipe: IO[bytes] = self.process.stdin
        self._pipe.write(msgspec.json.encode(header) + b"\n")
        self._pipe.flush()
        answer = self.process.stdout.readline()
        if answer != READY:
            code = self._finish()
            text = answer.decode(errors="replace").strip()
            raise RecordingError(text or f"the recorder process of {self.path} exited with status {code}")
        self.process.stdout.close()  # the child's later output goes to stderr
        self._fd = self._pipe.fileno()
        set_pipe_size = getattr(fcntl, "F_SETPIPE_SZ", None)  # Linux only
        if set_pipe_size is not None:
            with contextlib.suppress(OSError):  # a smaller pipe only means more, shorter waits
                fcntl.fcntl(self._fd, set_pipe_size, PIPE_BYTES)
        self._buffer = bytearray()
        self._key_bytes: dict[str, bytes] = {}
        self._truth_key = keys.truth()
        self._truths = 0
        self._truths_per_send = max(1, round(1.0 / config.dt))
        self.closed = False

    def on_message(self, key: str, payload: bytes) -> None:
        """Queue one message of the run for the child (the Bus callback)."""
        if self.closed:
            return
        key_bytes = self._key_bytes.get(key)
        if key_bytes is None:
            key_bytes = self._key_bytes[key] = key.encode()
        buffer = self._buffer
        buffer += FRAME.pack(len(key_bytes), len(payload))
        buffer += key_bytes
        buffer += payload
        if key == self._truth_key:
            self._truths += 1  # the truth of tick self._truths - 1
            if (self._truths - 1) % self._truths_per_send == 0:
                self._send()
        elif len(buffer) >= BUFFER_BYTES:
            self._send()

    def _send(self) -> None:
        view = memoryview(self._buffer)
        try:
            while view:
                view = view[os.write(self._fd, view) :]
        except BrokenPipeError:
            self.closed = True
            code = self._finish()
            raise RecordingError(
                f"the recorder process of {self.path} exited with status {code}"
                " (its message is above): the file holds what it wrote before"
            ) from None
        finally:
            view.release()
        self._buffer.clear()

    def close(self) -> None:
        """Send the rest, let the child finish the file and wait for it; safe to call twice."""
        if self.closed:
            return
        self._send()
        self.closed = True
        code = self._finish()
        if code != 0:
            raise RecordingError(f"the recorder process of {self.path} exited with status {code}")

    def _finish(self) -> int:
        """Close the pipe (the child's EOF) and wait for the child: its exit status."""
        with contextlib.suppress(BrokenPipeError):
            self._pipe.close()
        code = self.process.wait(timeout=EXIT_TIMEOUT_S)
        if self.process.stdout is not None and not self.process.stdout.closed:
            self.process.stdout.close()
        return code


def serve(source: IO[bytes], answer: IO[bytes]) -> int:
    """The child: open the Recorder from the header, record every frame, finish at EOF."""
    from recording.recorder import Recorder

    try:
        header = msgspec.json.decode(source.readline(), type=Header)
        recorder = Recorder(header.path, Keys(header.run), header.config, header.options)
        if header.nice:
            os.nice(header.nice)
    except (RecordingError, msgspec.DecodeError, OSError) as error:
        answer.write(f"{error}\n".encode())
        answer.flush()
        return 2
    answer.write(READY)
    answer.flush()
    os.dup2(2, answer.fileno())  # anything printed later goes to stderr, never into the pipe
    try:
        while len(head := source.read(FRAME.size)) == FRAME.size:
            key_length, payload_length = FRAME.unpack(head)
            key = source.read(key_length).decode()
            payload = source.read(payload_length)
            if len(payload) != payload_length:
                break  # the run died mid-frame: the frame is incomplete
            recorder.on_message(key, payload)
    finally:
        recorder.close()
    return 0


if __name__ == "__main__":
    sys.exit(serve(sys.stdin.buffer, sys.stdout.buffer))
