"""The recording's MCAP file, written by foxglove-sdk's compiled (Rust) MCAP writer.

Each file has its own ``foxglove.Context``, so its channels reach this file only
(not a live server, not another recording open in the same process). Chunks are
zstd-compressed on the calling thread; ``flush`` ends the open chunk and hands
it to the operating system, so a SIGKILL keeps every message written before the
last flush. The mcap package reads the file back (recording/reader.py).

The writer sets a message's publish time to its log time (the SDK takes one
time per message); the recorder puts the wall clock in ``/world/truth``.
"""

from __future__ import annotations

from typing import IO

import foxglove
from foxglove.mcap import MCAPWriteOptions

CHUNK_BYTES = 4 * 1024 * 1024
"""Chunks end at a flush (every sim second); this bound only caps a long second."""


class McapFile:
    """One MCAP file on an open binary stream: channels, messages, metadata, flush, close."""

    def __init__(self, stream: IO[bytes]) -> None:
        self.context = foxglove.Context()
        self.writer = foxglove.open_mcap(
            stream,
            context=self.context,
            writer_options=MCAPWriteOptions(profile="", chunk_size=CHUNK_BYTES, compression_threads=0),
        )

    def channel(
        self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes, message_encoding: str
    ) -> foxglove.Channel:
        """A channel of this file; ``channel.log(data, log_time=ns)`` writes one message."""
        schema = foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema_data)
        return foxglove.Channel(topic, message_encoding=message_encoding, schema=schema, context=self.context)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self.writer.write_metadata(name, values)

    def flush(self) -> None:
        """End the open chunk and write it out (what a crash after this keeps)."""
        self.writer.flush()

    def close(self) -> None:
        """Write the summary and the footer: the file is complete and indexed."""
        self.writer.close()
