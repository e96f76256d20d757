"""The recorder node: every message of a run to MCAP, for Foxglove and for ``formations report``.

- every key ``formations/<run>/<rest>`` on its own channel ``/<rest>``, transcoded
  from MessagePack to JSON with a JSON Schema generated from the protocol's types
  in the form viewers parse (recording/schemas.py; Foxglove does not decode
  msgpack channels; a field that is None is left out); ``world/truth`` and
  ``world/map`` are written in the record shapes of recording/records.py;
- ``/team/architecture`` at the start and at every switch;
- Foxglove channels ``/scene`` and ``/scene/arena`` (foxglove.SceneUpdate, see
  recording/scene.py), ``/tf`` (foxglove.FrameTransforms) and ``/events``
  (foxglove.Log), with the schemas the foxglove-sdk message classes carry;
- metadata: the scenario text, the seed, the faults, package versions, the phases.

The file is written by foxglove-sdk's compiled MCAP writer (recording/writer.py).
Log times (and publish times, which that writer sets equal) are sim time anchored
at the run's wall-clock start; each ``/world/truth`` record carries the wall clock
of its writing. The file is flushed (a complete chunk) every second of sim time,
so a SIGKILL loses at most that; a normal end or a signal finishes it.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterable
from functools import cache
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import IO, Any, cast

import foxglove
import msgspec
from foxglove.messages import FrameTransforms, Log, LogLevel, SceneUpdate

from protocol.codec import CodecError, decode_any
from protocol.keys import Keys
from protocol.malformed import MalformedLog
from protocol.messages import Cmd, Event, Message, RunConfig, Sense, TeamCommand, Truth, WorldMap
from recording import scene, schemas
from recording.reader import RecordingError
from recording.recorder_options import RecorderOptions
from recording.records import (
    ArchitectureRecord,
    RecordedTruth,
    architecture_record,
    event_record,
    map_record,
    truth_record,
)
from recording.writer import McapFile

log = logging.getLogger(__name__)

PACKAGES = ("attractor-formations", "eclipse-zenoh", "numpy", "msgspec", "mcap", "foxglove-sdk")
TRAIL_S = 30.0
"""The trail behind each robot, in sim seconds (a point every half second)."""


@cache
def json_schema(kind: Any) -> bytes:
    """The channel schema of ``kind``: viewer-parsable (recording/schemas.py)."""
    return json.dumps(schemas.viewer_schema(kind)).encode()


def open_exclusive(path: Path, claimed: bool) -> IO[bytes]:
    """The file to write: created here (a file that exists is an error), or ``claimed`` (created
    empty by recording.paths.claim, as the runner and the supervisor do)."""
    try:
        if claimed:
            stream = open(path, "r+b", buffering=0)  # noqa: SIM115 - closed in Recorder.close()
            if os.fstat(stream.fileno()).st_size:
                stream.close()
                raise RecordingError(f"{path} is not empty: a recording is claimed as an empty file")
            return stream
        path.parent.mkdir(parents=True, exist_ok=True)
        return open(path, "xb", buffering=0)  # noqa: SIM115 - closed in Recorder.close()
    except FileExistsError:
        raise RecordingError(f"{path} exists: give a new file name, or remove the file") from None
    except OSError as error:
        raise RecordingError(f"cannot write the recording {path}: {error.strerror}") from None


def package_versions() -> dict[str, str]:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


class Recorder:
    """Writes one run to ``path``; subscribe it to ``keys.recorded()`` or call ``on_message``.

    The senses and the commands come inside the world's truth, and each command
    carries its robot's state of the tick; they are written on their own channels
    (``/robot/<id>/sense``, ``/robot/<id>/cmd``, ``/robot/<id>/state``), as if received.
    """

    def __init__(self, path: str | Path, keys: Keys, config: RunConfig, options: RecorderOptions | None = None) -> None:
        options = options or RecorderOptions()
        self.path = Path(path)
        self.keys, self.config = keys, config
        self.start_ns = time.time_ns() if options.start_ns is None else options.start_ns
        self._stream: IO[bytes] = open_exclusive(self.path, options.claimed)
        self.writer = McapFile(self._stream)
        self._channels: dict[str, foxglove.Channel] = {}
        self.messages = 0
        self.strays = MalformedLog("recorder", lambda text: self.event(self._now, text, LogLevel.Warning, "recorder"))
        """Malformed messages, counted per topic and reported on /events at a bounded rate."""
        self.last_tick = -1  # of the latest truth written
        self.closed = False
        self._flush_every = max(1, round(1.0 / config.dt))
        self._radii = {r.id: r.radius for r in config.robots}
        self._bundled = {r.id: self._bundled_topics(r.id) for r in config.robots}
        """The channels of the truth's senses, cmds and the states the cmds carry, per robot."""
        self._relations = list(config.relations)
        self._target = config.target
        self._ir: dict[int, list[float]] = {}
        self._trails = {r.id: scene.Trail(r.id, int(TRAIL_S * 2)) for r in config.robots}
        self._pending: list[TeamCommand] = []
        self._seen_commands: set[int] = set()
        self._zeta = list(config.sensors.zeta)
        self.live = LiveView(options.live_port) if options.live_port is not None else None
        faults = options.faults or {f"link {k}": rule.describe() for k, rule in enumerate(config.faults)}
        self._write_metadata(config.scenario_text, config.metadata, faults)
        self._marks = sorted(
            [(round(r.from_s / config.dt), f"fault on: {r.describe()}") for r in config.faults]
            + [(round(r.until_s / config.dt), f"fault off: {r.describe()}") for r in config.faults if r.until_s < 1e11]
        )
        self._map: WorldMap = config.world
        self._write_architecture(0.0, config.formation, config.relations)
        self._write_arena(0.0)
        self.event(
            0.0, f"run {config.run}: scenario {config.scenario}, seed {config.seed}, {len(config.robots)} robots"
        )

    # --- channels ---------------------------------------------------------------

    def _bundled_topics(self, robot: int) -> tuple[str, str, str]:
        keys = self.keys
        return keys.topic(keys.sense(robot)), keys.topic(keys.cmd(robot)), keys.topic(keys.state(robot))

    def _channel(
        self, topic: str, schema_name: str, schema_encoding: str, data: bytes, message_encoding: str
    ) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self.writer.channel(
                topic, schema_name, schema_encoding, data, message_encoding
            )
        return channel

    def _json_channel(self, topic: str, kind: Any) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channel(topic, f"formations.{kind.__name__}", "jsonschema", json_schema(kind), "json")
        return channel

    def _write(self, channel: foxglove.Channel, t_s: float, data: bytes) -> None:
        channel.log(data, log_time=self.start_ns + round(t_s * 1e9))
        self.messages += 1

    def log_time(self, t_s: float) -> int:
        return self.start_ns + round(t_s * 1e9)

    def write_json(self, topic: str, t_s: float, record: Any) -> None:
        self._write(self._json_channel(topic, type(record)), t_s, schemas.encode(record))

    def write_foxglove(self, topic: str, t_s: float, message: SceneUpdate | FrameTransforms | Log) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            schema = type(message).get_schema()
            channel = self._channel(topic, schema.name, schema.encoding, bytes(schema.data), "protobuf")
        self._write(channel, t_s, message.encode())
        if self.live is not None:
            self.live.log(topic, message, self.log_time(t_s))

    # --- what is written ----------------------------------------------------------

    def _write_metadata(self, scenario_text: str, run_metadata: dict[str, str], faults: dict[str, str]) -> None:
        cfg = self.config
        self.writer.metadata("scenario", {"name": cfg.scenario, "text": scenario_text})
        self.writer.metadata(
            "run",
            {
                "run": cfg.run,
                "seed": str(cfg.seed),
                "dt": repr(cfg.dt),
                "start_ns": str(self.start_ns),
                "config": msgspec.json.encode(cfg).decode(),
                **run_metadata,
            },
        )
        self.writer.metadata("faults", {"count": str(len(faults)), **faults})
        self.writer.metadata("versions", package_versions())

    def _write_architecture(self, t_s: float, formation: str, relations: Iterable[Any]) -> None:
        record: ArchitectureRecord = architecture_record(t_s, formation, list(relations), list(self.config.robots))
        self.write_json("/team/architecture", t_s, record)

    def _write_arena(self, t_s: float) -> None:
        """``/scene/arena``: walls, obstacles and the target."""
        self.write_foxglove(
            "/scene/arena", t_s, scene.scene_update(scene.map_entities(self.log_time(t_s), self._map, self._target))
        )

    def event(self, t_s: float, text: str, level: LogLevel = LogLevel.Info, name: str = "supervisor") -> None:
        """A line on ``/events`` (foxglove.Log)."""
        self.write_foxglove(
            "/events", t_s, Log(timestamp=scene.timestamp(self.log_time(t_s)), level=level, message=text, name=name)
        )

    # --- the bus callback ---------------------------------------------------------

    def on_message(self, key: str, payload: bytes) -> None:
        """Record one message of the run (the Bus callback)."""
        if self.closed:
            return
        topic = self.keys.topic(key)
        try:
            message = decode_any(payload)
        except CodecError as error:
            self.strays.note(topic[1:], error)
            return
        if isinstance(message, Truth):
            for sense in message.senses:  # (a robot that joined live has no channels: its pose is in the truth)
                if sense.robot in self._bundled:
                    self._record(self._bundled[sense.robot][0], sense)
            for cmd in message.cmds:
                if cmd.robot in self._bundled:
                    sense_topic, cmd_topic, state_topic = self._bundled[cmd.robot]
                    told = cmd.state
                    if told is not None:  # the state the robot told its followers, relayed
                        if told.robot == cmd.robot and told.tick == cmd.tick:
                            self._record(state_topic, told)
                        else:
                            self.strays.note(
                                cmd_topic[1:],
                                f"the command of tick {cmd.tick} carries robot "
                                f"{told.robot}'s state of tick {told.tick}",
                            )
                        cmd = msgspec.structs.replace(cmd, state=None)
                    self._record(cmd_topic, cmd)
            self._on_truth(message)
            return
        self._record(topic, message)

    def _record(self, topic: str, message: Message) -> None:
        """One message on its own JSON channel (the run's configuration is in the metadata)."""
        kind = type(message)  # decoded messages are of the protocol's exact types
        if kind is RunConfig:
            return
        if kind is WorldMap:
            self._map = cast(WorldMap, message)
            self.write_json(topic, self._now, map_record(self._map))
            self._write_arena(self._now)
            return
        if kind is Event:
            event = cast(Event, message)
            self.write_json(topic, event.t_s, event_record(event, time.time_ns()))
            level = {"info": LogLevel.Info, "warning": LogLevel.Warning}.get(event.level, LogLevel.Error)
            self.event(event.t_s, event.text, level, event.source)
            return
        self.write_json(topic, self._time_of(message), message)
        if kind is Sense:
            sense = cast(Sense, message)
            self._ir[sense.robot] = sense.ir_m
        elif kind is TeamCommand:
            command = cast(TeamCommand, message)
            if command.seq not in self._seen_commands:  # a resent one (to a new agent) once
                self._seen_commands.add(command.seq)
                self._pending.append(command)

    _now = 0.0

    @property
    def malformed(self) -> int:
        """Malformed messages received so far."""
        return self.strays.total

    def _time_of(self, message: Message) -> float:
        t = getattr(message, "t_s", None)
        if t is not None:
            return float(t)
        if isinstance(message, Cmd):
            return message.tick * self.config.dt
        return self._now

    def _on_truth(self, truth: Truth) -> None:
        t = truth.t_s
        self._now = t
        self.last_tick = max(self.last_tick, truth.tick)
        while self._marks and self._marks[0][0] <= truth.tick:
            self.event(t, self._marks.pop(0)[1], LogLevel.Warning, "faults")
        for command in [c for c in self._pending if c.tick <= truth.tick]:
            self._pending.remove(command)
            for spec in command.joins or []:  # a robot that joins live: its channels and trail
                self._radii[spec.id] = spec.radius
                self._bundled[spec.id] = self._bundled_topics(spec.id)
                self._trails.setdefault(spec.id, scene.Trail(spec.id, int(TRAIL_S * 2)))
            if command.relations is not None:  # as the agents do: a robot it leaves out keeps its relation
                merged = {r.robot: r for r in [*self._relations, *command.relations]}
                self._relations = sorted(merged.values(), key=lambda r: r.robot)
                self._write_architecture(
                    t, "custom" if command.joins else command.formation or "custom", self._relations
                )
                if not command.joins:
                    self.event(t, f"formation switch to {command.formation}")
            if command.target is not None:
                self._target = command.target
                self._write_arena(t)
                self.event(t, f"target moved to ({command.target[0]:.2f}, {command.target[1]:.2f})")
        record: RecordedTruth = truth_record(truth, time.time_ns())
        self.write_json("/world/truth", t, record)
        t_ns = self.log_time(t)
        entities = scene.robot_entities(
            t_ns, truth, self._radii, self._ir, self._zeta, self.config.sensors.range_m, self._relations
        )
        second = truth.tick % self._flush_every == 0
        if truth.tick % max(1, self._flush_every // 2) == 0:
            for r in truth.robots:
                if r.id in self._trails:
                    self._trails[r.id].add(r.x, r.y)
        entities += scene.trail_entities(t_ns, self._trails, truth)
        if second and truth.tick > 0:
            self._write_arena(t)
        self.write_foxglove("/scene", t, scene.scene_update(entities))
        self.write_foxglove("/tf", t, scene.transforms(t_ns, truth, self._relations, self._map))
        if second:
            self.writer.flush()

    def close(self) -> None:
        """Finish the file: summary and index written; safe to call twice."""
        if self.closed:
            return
        self.strays.flush()
        self.closed = True
        self.writer.close()
        self._stream.close()
        if self.live is not None:
            self.live.close()


class LiveView:
    """The recorder's Foxglove channels served live, on two endpoints.

    ``ws://127.0.0.1:<port>``: foxglove-sdk's server (subprotocol ``foxglove.sdk.v1``,
    the current Foxglove app). ``ws://127.0.0.1:<port + 1>``: PyPI's foxglove-websocket
    (subprotocol ``foxglove.websocket.v1``, which Lichtblick speaks), run on its own
    asyncio loop in a daemon thread.
    """

    def __init__(self, port: int) -> None:
        import foxglove
        from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel

        self.server = foxglove.start_server(name="attractor-formations", port=port)
        self.channels: dict[str, Any] = {
            "/scene": SceneUpdateChannel("/scene"),
            "/scene/arena": SceneUpdateChannel("/scene/arena"),
            "/tf": FrameTransformsChannel("/tf"),
            "/events": LogChannel("/events"),
        }
        self.websocket_v1 = WebsocketV1(
            port + 1, {"/scene": SceneUpdate, "/scene/arena": SceneUpdate, "/tf": FrameTransforms, "/events": Log}
        )

    def log(self, topic: str, message: Any, log_time_ns: int) -> None:
        channel = self.channels.get(topic)
        if channel is not None:
            channel.log(message, log_time=log_time_ns)
            self.websocket_v1.send(topic, message.encode(), log_time_ns)

    def close(self) -> None:
        for channel in self.channels.values():
            channel.close()
        self.server.stop()
        self.websocket_v1.close()


class WebsocketV1:
    """A ``foxglove.websocket.v1`` server (foxglove-websocket) of protobuf channels."""

    def __init__(self, port: int, kinds: dict[str, Any]) -> None:
        import asyncio
        import base64
        import threading

        from foxglove_websocket.server import FoxgloveServer

        self.loop = asyncio.new_event_loop()
        self.ids: dict[str, Any] = {}
        ready = threading.Event()

        async def serve() -> None:
            self.server = FoxgloveServer("127.0.0.1", port, "attractor-formations", logger=logging.getLogger("live"))
            self.server.start()
            await self.server.wait_opened()
            for topic, kind in kinds.items():
                schema = kind.get_schema()
                self.ids[topic] = await self.server.add_channel(
                    {
                        "topic": topic,
                        "encoding": "protobuf",
                        "schemaName": schema.name,
                        "schema": base64.b64encode(bytes(schema.data)).decode(),
                        "schemaEncoding": "protobuf",
                    }
                )
            ready.set()

        self.thread = threading.Thread(target=self.loop.run_forever, name="live-websocket-v1", daemon=True)
        self.thread.start()
        asyncio.run_coroutine_threadsafe(serve(), self.loop)
        if not ready.wait(10):
            raise OSError(f"the foxglove.websocket.v1 server did not start on port {port}")

    def send(self, topic: str, data: bytes, log_time_ns: int) -> None:
        import asyncio

        asyncio.run_coroutine_threadsafe(self.server.send_message(self.ids[topic], log_time_ns, data), self.loop)

    def close(self) -> None:
        import asyncio

        async def stop() -> None:
            self.server.close()
            await self.server.wait_closed()

        asyncio.run_coroutine_threadsafe(stop(), self.loop).result(timeout=10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=10)
