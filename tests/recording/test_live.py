"""--live: the recorder's Foxglove channels served over foxglove-sdk's WebSocket server."""

from __future__ import annotations

import base64
import os
import socket
import time

from foxglove.messages import Log, LogLevel

from protocol.transport import free_tcp_endpoint
from recording.recorder import LiveView
from recording.scene import timestamp


def _handshake(port: int, subprotocol: str) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5) as client:
        key = base64.b64encode(os.urandom(16)).decode()
        client.sendall(
            "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Sec-WebSocket-Protocol: {subprotocol}\r\n\r\n".encode()
        )
        received = b""
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and not all(
            t in received for t in (b"/scene", b"/scene/arena", b"/tf", b"/events")
        ):
            chunk = client.recv(65536)
            if not chunk:
                break
            received += chunk
    return received


def test_the_second_endpoint_speaks_foxglove_websocket_v1_as_lichtblick_asks() -> None:
    port = int(free_tcp_endpoint().rsplit(":", 1)[1])
    live = LiveView(port)
    try:
        received = _handshake(port + 1, "foxglove.websocket.v1")
        assert received.startswith(b"HTTP/1.1 101")
        assert b"Sec-WebSocket-Protocol: foxglove.websocket.v1" in received
        assert b"foxglove.SceneUpdate" in received and b"foxglove.Log" in received
        assert all(t in received for t in (b"/scene", b"/scene/arena", b"/tf", b"/events"))
        # the sdk's endpoint refuses that subprotocol (what Lichtblick meets on the first port)
        assert not _handshake(port, "foxglove.websocket.v1").startswith(b"HTTP/1.1 101")
    finally:
        live.close()


def test_live_view_advertises_the_foxglove_channels() -> None:
    port = int(free_tcp_endpoint().rsplit(":", 1)[1])
    live = LiveView(port)
    try:
        live.log(
            "/events", Log(timestamp=timestamp(0), level=LogLevel.Info, message="hello", name="test"), time.time_ns()
        )
        with socket.create_connection(("127.0.0.1", port), timeout=5) as client:
            key = base64.b64encode(os.urandom(16)).decode()
            client.sendall(
                "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n".encode()
            )
            received = b""
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline and not all(t in received for t in (b"/scene", b"/tf", b"/events")):
                received += client.recv(65536)
        assert received.startswith(b"HTTP/1.1 101")
        assert b"foxglove.SceneUpdate" in received and b"foxglove.Log" in received
        assert all(t in received for t in (b"/scene", b"/tf", b"/events"))
    finally:
        live.close()
