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
from recording.records import ArchitectureRecord, TruthRecord, WallClock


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
    command: int | None = None
    """The seq of the last team command the agent applied (None: not recorded)."""


class ClockRecord(msgspec.Struct):
    """The tick of a ``/world/tick`` or a ``/run/control`` message (the rest is not needed here)."""

    tick: int
    action: str = ""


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
    wall_span_ns: tuple[int, int] = (0, 0)
    """The wall clock of the first and the last truth record."""
    last_diag: dict[int, LinkCounters] = field(default_factory=dict)
    """Each robot's last diagnostic counters (what its links saw)."""
    events: list[str] = field(default_factory=list)
    world_last_tick: int | None = None
    """The last tick the world says it finished: its ``run/control`` end, else the tick before
    its latest ``/world/tick`` (None: neither is recorded)."""

    @property
    def config(self) -> RunConfig:
        try:
            return msgspec.json.decode(self.metadata["run"]["config"], type=RunConfig)
        except (KeyError, msgspec.DecodeError) as error:
            raise RecordingError(f"{self.path}: no run configuration in the metadata ({error})") from None

    @property
    def robot_count(self) -> int:
        """The team's size: the run configuration's, else the largest id seen plus one."""
        try:
            return len(self.config.robots)
        except RecordingError:
            return 1 + max((r.id for t in self.truths for r in t.robots), default=-1)

    def ticks(self) -> list[int]:
        """The tick of each truth record, in file order."""
        return [t.tick for t in self.truths]

    def poses(self) -> np.ndarray:
        """(T, N, 3) x, y, phi of every robot, in id order, a row per truth record (NaN for a
        robot that a record leaves out)."""
        n = self.robot_count
        out = np.full((len(self.truths), n, 3), np.nan)
        for k, t in enumerate(self.truths):
            for r in t.robots:
                if 0 <= r.id < n:
                    out[k, r.id] = (r.x, r.y, r.phi)
        return out

    def alive(self) -> np.ndarray:
        """(T, N) whether each robot's agent was alive (as the world saw it), in id order
        (False for a robot that a record leaves out)."""
        n = self.robot_count
        out = np.zeros((len(self.truths), n), dtype=bool)
        for k, t in enumerate(self.truths):
            for r in t.robots:
                if 0 <= r.id < n:
                    out[k, r.id] = r.alive
        return out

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
                        yield RecordedMessage(
                            channel.topic,
                            schema.name if schema else "",
                            channel.message_encoding,
                            schema,
                            record.log_time,
                            record.publish_time,
                            record.data,
                        )
            except (McapError, EOFError, struct.error, KeyError, ValueError):
                return  # cut off mid-record: everything before it was yielded
            except Exception:  # noqa: BLE001 - a damaged chunk (zstd, lz4): keep what came before
                return
    except OSError as error:
        raise RecordingError(f"cannot read {path}: {error}") from None


def read_recording(path: str | Path) -> Recording:
    """The truth, the architecture and the metadata of a recorded run."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"no recording at {path}")
    try:
        with open(path, "rb") as stream:
            if stream.read(8) != b"\x89MCAP0\r\n":
                raise RecordingError(f"{path} is not an MCAP file: give a recording made by `formations run`")
    except OSError as error:
        raise RecordingError(f"cannot read {path}: {error.strerror or error}") from None
    result = Recording(path)
    truth_decoder = msgspec.json.Decoder(TruthRecord)  # the wall clock left out: truths compare
    wall_decoder = msgspec.json.Decoder(WallClock)
    walls: list[bytes] = []  # the first and the last truth's data
    architecture_decoder = msgspec.json.Decoder(ArchitectureRecord)
    counters_decoder = msgspec.json.Decoder(LinkCounters)
    clock_decoder = msgspec.json.Decoder(ClockRecord)
    clock_last, end = -1, None
    for item in iter_messages(path):
        if isinstance(item, Metadata):
            result.metadata[item.name] = dict(item.metadata)
            continue
        try:
            if item.topic == "/world/truth":
                result.truths.append(truth_decoder.decode(item.data))
                walls[1:] = [item.data]
            elif item.topic == "/team/architecture":
                result.architectures.append(architecture_decoder.decode(item.data))
            elif item.topic.endswith("/diag"):
                counters = counters_decoder.decode(item.data)
                result.last_diag[counters.robot] = counters
            elif item.topic == "/world/tick":
                clock_last = max(clock_last, clock_decoder.decode(item.data).tick)
            elif item.topic == "/run/control":
                control = clock_decoder.decode(item.data)
                if control.action == "end":
                    end = control.tick
        except msgspec.DecodeError as error:
            raise RecordingError(
                f"{path}: its {item.topic} messages are not this project's ({error}): "
                "give a recording made by `formations run`"
            ) from None
    # a tick's truth goes out with the next tick's clock (world/node.py): the tick before the
    # latest clock tick is the last one the world is known to have finished
    result.world_last_tick = end if end is not None else clock_last - 1 if clock_last >= 1 else None
    with open(path, "rb") as stream:
        stream.seek(-8, 2)
        result.complete = stream.read(8) == b"\x89MCAP0\r\n"
    if not result.truths:
        raise RecordingError(
            f"{path} holds no /world/truth messages: give a recording made by "
            "`formations run` (a file cut off before its first tick has none)"
        )
    try:
        first, last = (wall_decoder.decode(data).wall_ns for data in (walls[0], walls[-1]))
    except msgspec.DecodeError as error:
        raise RecordingError(
            f"{path}: its /world/truth wall_ns is not this project's ({error}): "
            "give a recording made by `formations run`"
        ) from None
    result.wall_span_ns = (first, last)
    return result
