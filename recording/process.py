"""The recorder as its own OS process: ``formations record --run RUN --out FILE``.

Subscribes to ``formations/<run>/**`` and writes the same MCAP as the
in-process recorder; finishes the file when the world announces the end,
and on SIGTERM or Ctrl-C.  Every PROGRESS_EVERY ticks it publishes the latest
truth it has written on ``recorder/progress``: a lockstep world keeps within a
window of it (world/process.py), so a recorder starved of CPU slows the run
rather than losing truths.  Its session's lease is RECORDER_LEASE_MS: the others
keep their links to it through a stall of that long.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from protocol.codec import CodecError, decode, encode
from protocol.keys import Keys
from protocol.messages import Control, RunConfig, WorldTick
from protocol.transport import add_transport_arguments, config_from_args, mesh_peers, stop_on_signals
from protocol.zenoh_bus import ZenohBus
from recording.reader import RecordingError
from recording.recorder import Recorder
from recording.recorder_options import RecorderOptions

log = logging.getLogger("recorder")

PROGRESS_EVERY = 10
"""Ticks between two progress messages (and the last truth of the run)."""

RECORDER_LEASE_MS = 30_000
"""The recorder's zenoh lease: how long the others keep their links to it when it says
nothing (a recorder starved of CPU, or stopped, for a few seconds keeps every link and
every truth; with the 1 s lease of the others it lost them)."""

GRACE_S = 0.3
"""After the world's last truth, how long the last agents' messages may still arrive."""

DRAIN_S = 10.0
"""After the world's end, the longest wait for its last truth: each key expression has its
own delivery thread, so the end (on run/control) can overtake a backlog of world/truth
(the recorder runs under SCHED_IDLE in lockstep and may be behind)."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formations record", description=__doc__)
    p.add_argument("--run", required=True, help="the run's name")
    p.add_argument("--out", type=Path, required=True, metavar="RUN.mcap", help="the file to write")
    p.add_argument(
        "--claimed",
        action="store_true",
        help="--out exists, created empty for this run (by the supervisor); without it "
        "the recorder creates --out itself and refuses a file that exists",
    )
    p.add_argument("--start-ns", type=int, help="wall-clock anchor of sim time 0 (ns since 1970)")
    p.add_argument(
        "--live",
        type=int,
        metavar="PORT",
        help="also serve /scene, /scene/arena, /tf and /events live on ws://127.0.0.1:PORT "
        "(Foxglove) and PORT+1 (Lichtblick)",
    )
    p.add_argument(
        "--nice",
        type=int,
        default=0,
        metavar="N",
        help="lower this process's CPU priority by N (os.nice): the recorder is off the critical path",
    )
    p.add_argument(
        "--idle",
        action="store_true",
        help="run under the SCHED_IDLE policy: only on CPU time that no other process "
        "wants (the supervisor passes it in lockstep, where the recorder catches "
        "up between ticks)",
    )
    add_transport_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="recorder: %(message)s")
    if args.idle:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    if args.nice:
        os.nice(args.nice)
    keys = Keys(args.run)
    done = stop_on_signals()
    bus = ZenohBus(config_from_args(args, lease_ms=RECORDER_LEASE_MS))
    recorder: Recorder | None = None
    try:
        config = decode(bus.fetch(keys.run_config()), RunConfig)
        options = RecorderOptions(start_ns=args.start_ns or time.time_ns(), live_port=args.live, claimed=args.claimed)
        recorder = Recorder(args.out, keys, config, options)

        end: list[int] = []  # the world's last tick, once its end is heard
        drained = threading.Event()

        progress, truth = keys.progress(), keys.truth()
        # what a stopped process must not lose (zenoh-ext's cache and recovery; deploy/acl.py):
        # the truths, and the latest progress (the world may be waiting for it)
        bus.keep(progress, 1)
        bus.recover(truth)
        bus.advertise(progress)

        def tell_progress() -> None:
            assert recorder is not None
            if recorder.last_tick >= 0:
                bus.publish(progress, encode(WorldTick(tick=recorder.last_tick, t_s=recorder.last_tick * config.dt)))

        def on_message(key: str, payload: bytes) -> None:
            assert recorder is not None
            recorder.on_message(key, payload)
            if key == truth:
                tick = recorder.last_tick
                if tick % PROGRESS_EVERY == 0 or tick >= config.ticks or end:
                    tell_progress()
            elif key == keys.control():
                try:
                    control = decode(payload, Control)
                except CodecError:
                    return
                if control.action == "end":
                    end.append(control.tick)
                    tell_progress()
                    done.set()
            if end and recorder.last_tick >= end[0]:
                drained.set()

        for key_expr in keys.recorded():
            bus.subscribe(key_expr, on_message)
        bus.go_live(keys.alive("recorder"), mesh_peers(args, len(config.robots)))
        while not done.wait(0.5):
            pass
        if end and not drained.wait(DRAIN_S):
            print(
                f"recorder: the world's last truth (tick {end[0]}) did not come within {DRAIN_S:.0f} s of its end",
                file=sys.stderr,
            )
        time.sleep(GRACE_S)
    except (TimeoutError, CodecError, OSError, RecordingError) as error:
        print(f"recorder: {error}", file=sys.stderr)
        return 1
    finally:
        with bus.lock:
            if recorder is not None:
                recorder.close()
        bus.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
