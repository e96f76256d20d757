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


def test_live_view_advertises_the_foxglove_channels() -> None:
    port = int(free_tcp_endpoint().rsplit(":", 1)[1])
    live = LiveView(port)
    try:
        live.log("/events", Log(timestamp=timestamp(0), level=LogLevel.Info, message="hello",
                                name="test"), time.time_ns())
        with socket.create_connection(("127.0.0.1", port), timeout=5) as client:
            key = base64.b64encode(os.urandom(16)).decode()
            client.sendall(
                "GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n".encode())
            received = b""
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline and not all(
                    t in received for t in (b"/scene", b"/tf", b"/events")):
                received += client.recv(65536)
        assert received.startswith(b"HTTP/1.1 101")
        assert b"foxglove.SceneUpdate" in received and b"foxglove.Log" in received
        assert all(t in received for t in (b"/scene", b"/tf", b"/events"))
    finally:
        live.close()
