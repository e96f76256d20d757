"""zenoh-ext's recovery under the run's access control and mutual TLS: a cut link loses nothing.

The recorder's link to the world (or to the router) goes through a proxy that stops
forwarding for 3 s while the world publishes its truths: both sides expire the 1 s lease,
close the link and make it again, and what was in flight is lost.  A plain subscriber
misses those truths; ``subscribe_recovering`` gets them from the world's cache
(``keep``): every truth, in order, once.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from deploy.identities import RunIdentities
from protocol.keys import Keys
from protocol.transport import free_tcp_endpoint, zenoh_config
from protocol.zenoh_bus import ZenohBus

CUT_S = 3.0
"""Longer than the 1 s lease: the link is closed on both sides."""

PERIOD_S = 0.05
BEFORE, DURING, AFTER = 20, int(CUT_S / PERIOD_S), 20


class CuttableProxy:
    """A TCP proxy on loopback to ``port`` whose forwarding stops while ``cut`` is set (and
    refuses new connections then); ``mend`` clears it and closes the stalled connections."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.cut = threading.Event()
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.endpoint = f"tls/127.0.0.1:{self.listener.getsockname()[1]}"
        self.open: list[socket.socket] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.listener.accept()
            except OSError:
                return
            if self.cut.is_set():
                client.close()
                continue
            server = socket.create_connection(("127.0.0.1", self.port))
            with self.lock:
                self.open += [client, server]
            threading.Thread(target=self._pump, args=(client, server), daemon=True).start()
            threading.Thread(target=self._pump, args=(server, client), daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := source.recv(65536):
                while self.cut.is_set():
                    time.sleep(0.01)
                sink.sendall(data)
        for end in (source, sink):
            with contextlib.suppress(OSError):
                end.shutdown(socket.SHUT_RDWR)

    def mend(self) -> None:
        self.cut.clear()
        with self.lock:
            stalled, self.open = self.open, []
        for end in stalled:
            with contextlib.suppress(OSError):
                end.shutdown(socket.SHUT_RDWR)
            end.close()

    def close(self) -> None:
        self.listener.close()
        self.mend()


@contextlib.contextmanager
def buses(tmp_path: Path, topology: str) -> Iterator[tuple[ZenohBus, ZenohBus, CuttableProxy]]:
    """The world's bus and the recorder's, with the run's identities; the recorder's link
    (to the world as peers, to the router otherwise) through a CuttableProxy."""
    keys = Keys("cut")
    identities = RunIdentities(tmp_path / "keys", keys, [0])
    listen = free_tcp_endpoint(protocol="tls")
    port = int(listen.rsplit(":", 1)[1])
    opened: list[ZenohBus] = []
    proxy = CuttableProxy(port)
    try:
        if topology == "peer":
            world_config = zenoh_config("peer", listen=[listen], identity=identities.directory("world"), gossip=False)
        else:  # the world a client of the router (the supervisor's identity), as in a router run
            router = zenoh_config("router", listen=[listen], identity=identities.directory("supervisor"), gossip=False)
            opened.append(ZenohBus(router))
            world_config = zenoh_config("client", connect=[listen], identity=identities.directory("world"))
        world = ZenohBus(world_config)
        opened.append(world)
        mode = "peer" if topology == "peer" else "client"
        recorder = ZenohBus(
            zenoh_config(mode, connect=[proxy.endpoint], identity=identities.directory("recorder"), gossip=False)
        )
        opened.append(recorder)
        yield world, recorder, proxy
    finally:
        for bus in reversed(opened):
            bus.close()
        proxy.close()


@pytest.mark.parametrize("topology", ["peer", "router"])
def test_a_cut_link_loses_no_kept_truth(tmp_path: Path, topology: str) -> None:
    keys = Keys("cut")
    with buses(tmp_path, topology) as (world, recorder, proxy):
        world.keep(keys.truth(), BEFORE + DURING + AFTER)
        recovered: list[int] = []
        plain: list[int] = []
        recorder.subscribe_recovering(keys.truth(), lambda key, payload: recovered.append(int(payload)))
        recorder.subscribe(keys.truth(), lambda key, payload: plain.append(int(payload)))
        linked = threading.Event()
        recorder.subscribe(keys.tick(), lambda key, payload: linked.set())
        deadline = time.monotonic() + 10.0
        while not linked.is_set():  # the subscriptions have reached the world
            assert time.monotonic() < deadline, "the recorder never heard the world"
            world.publish(keys.tick(), b"probe")
            time.sleep(0.05)

        published = 0

        def publish(count: int) -> None:
            nonlocal published
            for _ in range(count):
                world.publish(keys.truth(), str(published).encode())
                published += 1
                time.sleep(PERIOD_S)

        publish(BEFORE)
        proxy.cut.set()
        publish(DURING)
        proxy.mend()
        publish(AFTER)
        deadline = time.monotonic() + 15.0
        while len(recovered) < published and time.monotonic() < deadline:
            time.sleep(0.05)
        with recorder.lock:
            got, lost = list(recovered), sorted(set(range(published)) - set(plain))
    assert lost, "the cut lost nothing on the plain subscriber: the link was never cut"
    assert got == list(range(published)), (len(got), sorted(set(range(published)) - set(got))[:10])
