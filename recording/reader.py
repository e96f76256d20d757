"""Reading a recording back: complete files and files cut off by a crash alike.

A file whose writer was SIGKILLed has no summary, so ``make_reader`` cannot
open it; the stream reader still yields every complete record up to the last
flushed chunk, which is all the measures need.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from protocol.messages import RunConfig
from recording.records import ArchitectureRecord, TruthRecord


class LinkCounters(msgspec.Struct):
    """The counters of a Diag message (the rest of it is not needed here)."""

    robot: int
    tick: int
    received: int = 0
    stale: int = 0
    malformed: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0
    leader_losses: int = 0


class RecordingError(ValueError):
    """A file that is not a readable recording of a run."""


@dataclass
class RecordedMessage:
    topic: str
    schema_name: str
    encoding: str
    schema: Schema | None
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class Recording:
    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    truths: list[TruthRecord] = field(default_factory=list)
    architectures: list[ArchitectureRecord] = field(default_factory=list)
    complete: bool = False
    publish_span_ns: tuple[int, int] = (0, 0)
    last_diag: dict[int, LinkCounters] = field(default_factory=dict)
    """Each robot's last diagnostic counters (what its links saw)."""
    events: list[str] = field(default_factory=list)

    @property
    def config(self) -> RunConfig:
        try:
            return msgspec.json.decode(self.metadata["run"]["config"], type=RunConfig)
        except (KeyError, msgspec.DecodeError) as error:
            raise RecordingError(f"{self.path}: no run configuration in the metadata ({error})") from None

    def poses(self) -> np.ndarray:
        """(T, N, 3) x, y, phi of every robot, in id order."""
        return np.array([[(r.x, r.y, r.phi) for r in sorted(t.robots, key=lambda r: r.id)]
                         for t in self.truths], dtype=float)

    def alive(self) -> np.ndarray:
        """(T, N) whether each robot's agent was alive (as the world saw it), in id order."""
        return np.array([[r.alive for r in sorted(t.robots, key=lambda r: r.id)]
                         for t in self.truths], dtype=bool)

    def contacts(self) -> list[list[tuple[int, str, int]]]:
        return [[(c.a, c.other, c.index) for c in t.contacts] for t in self.truths]


def iter_messages(path: str | Path) -> Iterator[RecordedMessage | Metadata]:
    """Every message and metadata record of the file, in order; stops quietly at a cut-off end."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    try:
        with open(path, "rb") as stream:
            try:
                for record in StreamReader(stream).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Metadata):
                        yield record
                    elif isinstance(record, Message):
                        channel = channels[record.channel_id]
                        schema = schemas.get(channel.schema_id)
                        yield RecordedMessage(channel.topic, schema.name if schema else "",
                                              channel.message_encoding, schema, record.log_time,
                                              record.publish_time, record.data)
            except (McapError, EOFError, struct.error, KeyError, ValueError):
                return  # cut off mid-record: everything before it was yielded
    except OSError as error:
        raise RecordingError(f"cannot read {path}: {error}") from None


def read_recording(path: str | Path) -> Recording:
    """The truth, the architecture and the metadata of a recorded run."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"no recording at {path}")
    with open(path, "rb") as stream:
        if stream.read(8) != b"\x89MCAP0\r\n":
            raise RecordingError(f"{path} is not an MCAP file")
    result = Recording(path)
    first, last = 0, 0
    truth_decoder = msgspec.json.Decoder(TruthRecord)
    architecture_decoder = msgspec.json.Decoder(ArchitectureRecord)
    counters_decoder = msgspec.json.Decoder(LinkCounters)
    for item in iter_messages(path):
        if isinstance(item, Metadata):
            result.metadata[item.name] = dict(item.metadata)
            continue
        first = first or item.publish_time
        last = item.publish_time
        if item.topic == "/world/truth":
            result.truths.append(truth_decoder.decode(item.data))
        elif item.topic == "/team/architecture":
            result.architectures.append(architecture_decoder.decode(item.data))
        elif item.topic.endswith("/diag"):
            counters = counters_decoder.decode(item.data)
            result.last_diag[counters.robot] = counters
    with open(path, "rb") as stream:
        stream.seek(-8, 2)
        result.complete = stream.read(8) == b"\x89MCAP0\r\n"
    result.publish_span_ns = (first, last)
    if not result.truths:
        raise RecordingError(f"{path} holds no /world/truth messages")
    return result
