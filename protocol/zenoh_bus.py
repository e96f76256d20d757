"""The Bus over Eclipse Zenoh (1.x), behind the same interface as the in-process Bus.

Callbacks are serialized by one lock per bus, so a node sees its messages one
at a time, as on the in-process Bus.  Publishers are declared once per key and
block rather than drop under congestion (lockstep must lose nothing).  The
session is closed on exit: a process that leaves a callback subscriber
declared would hang.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh
import zenoh.ext

from protocol.bus import Callback

log = logging.getLogger(__name__)

HEARTBEAT_S = 0.5
"""An ``advertise_cached`` publisher's heartbeat period: within it of its link coming back, a
subscriber that missed the last puts sees it and recovers them."""


class ZenohSubscription:
    def __init__(self, subscriber: Any) -> None:
        self._subscriber = subscriber

    def undeclare(self) -> None:
        if self._subscriber is not None:
            with contextlib.suppress(zenoh.ZError):
                self._subscriber.undeclare()
            self._subscriber = None


class Latest:
    """The latest payload on a key expression, kept by zenoh (a ring of one) until taken: no
    Python callback runs per message (what an observer that looks now and then needs)."""

    def __init__(self, subscriber: Any) -> None:
        self._subscriber = subscriber

    def take(self) -> bytes | None:
        """The payload that came since the last take (the newest if several), or None."""
        try:
            sample = self._subscriber.try_recv()
        except zenoh.ZError:  # undeclared: the bus is closed
            return None
        return None if sample is None else bytes(sample.payload.to_bytes())

    def undeclare(self) -> None:
        ZenohSubscription(self._subscriber).undeclare()


class ZenohBus:
    """A Bus on one zenoh session."""

    def __init__(self, config: zenoh.Config) -> None:
        self.session = zenoh.open(config)
        self.lock = threading.RLock()
        self._publishers: dict[str, Any] = {}
        self._subscriptions: list[ZenohSubscription] = []
        self._tokens: list[Any] = []
        self._kept: list[tuple[zenoh.KeyExpr, int]] = []  # see keep
        self._recovered: set[str] = set()  # see recover
        self._closed = False

    def publish(self, key: str, payload: bytes) -> None:
        if self._closed:
            return
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self._declare(key)
        publisher.put(payload)

    def _declare(self, key: str) -> Any:
        samples = next((samples for expr, samples in self._kept if expr.includes(key)), 0)
        if samples:
            self.advertise_cached(key, samples)
            return self._publishers[key]
        publisher = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._publishers[key] = publisher
        return publisher

    def keep(self, key_expr: str, samples: int) -> None:
        """Every key of ``key_expr`` this bus publishes on goes through ``advertise_cached``
        with ``samples``: say it before the first publish (or advertise) of those keys."""
        self._kept.append((zenoh.KeyExpr(key_expr), samples))

    def recover(self, key_expr: str) -> None:
        """``subscribe(key_expr, ...)`` is ``subscribe_recovering``: say it before subscribing."""
        self._recovered.add(key_expr)

    def advertise_cached(self, key: str, samples: int, heartbeat_s: float = HEARTBEAT_S) -> None:
        """Declare the key's publisher as zenoh-ext's AdvancedPublisher: it keeps its last
        ``samples`` puts for ``subscribe_recovering`` subscribers that missed them, numbers
        its puts, and heartbeats its latest number every ``heartbeat_s`` (so a subscriber
        also sees that it missed the last ones).  Its extra key expressions are the key's
        ``@adv/pub/...`` (deploy/acl.py)."""
        block = zenoh.CongestionControl.BLOCK
        self._publishers[key] = zenoh.ext.declare_advanced_publisher(
            self.session,
            key,
            congestion_control=block,
            cache=zenoh.ext.CacheConfig(samples, replies_config=zenoh.ext.RepliesConfig(congestion_control=block)),
            sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=heartbeat_s, sporadic_heartbeat=None),
        )

    def _deliverer(self, callback: Callback) -> Callable[[zenoh.Sample], None]:
        """zenoh's sample handler for ``callback``: under the bus's lock, never after close."""

        def deliver(sample: zenoh.Sample) -> None:
            with self.lock:
                if self._closed:
                    return
                try:
                    callback(str(sample.key_expr), sample.payload.to_bytes())
                except Exception:  # a node's bug must not kill zenoh's thread silently
                    log.exception("callback on %s failed", sample.key_expr)

        return deliver

    def subscribe_recovering(self, key_expr: str, callback: Callback) -> ZenohSubscription:
        """``subscribe`` as zenoh-ext's AdvancedSubscriber: the puts of an ``advertise_cached``
        publisher that it missed (a gap in their numbers, or a heartbeat past the last one
        it has) it queries from that publisher's cache, and delivers every put in order;
        what the cache no longer holds is logged as missed."""
        deliver = self._deliverer(callback)

        def missed(miss: zenoh.ext.Miss) -> None:
            log.warning("%s: %d samples missed and not recovered", key_expr, miss.nb)

        subscriber = zenoh.ext.declare_advanced_subscriber(
            self.session, key_expr, deliver, recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True)
        )
        self._subscriptions.append(ZenohSubscription(subscriber.sample_miss_listener(missed)))
        subscription = ZenohSubscription(subscriber)
        self._subscriptions.append(subscription)
        return subscription

    def advertise(self, key: str) -> None:
        """Declare the key's publisher now (zenoh's declare_publisher), not on the first put."""
        if key not in self._publishers:
            self._declare(key)

    def has_subscribers(self, key: str) -> bool:
        """Zenoh's matching status of the key's publisher (declared on first use)."""
        publisher = self._publishers.get(key) or self._declare(key)
        status: Any = publisher.matching_status
        return bool(status.matching)

    def subscribe(self, key_expr: str, callback: Callback) -> ZenohSubscription:
        if key_expr in self._recovered:
            return self.subscribe_recovering(key_expr, callback)

        deliver = self._deliverer(callback)
        subscription = ZenohSubscription(self.session.declare_subscriber(key_expr, deliver))
        self._subscriptions.append(subscription)
        return subscription

    def latest(self, key_expr: str) -> Latest:
        """Keep only the latest message on ``key_expr``, for ``Latest.take`` (zenoh's RingChannel)."""
        latest = Latest(self.session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(1)))
        self._subscriptions.append(ZenohSubscription(latest._subscriber))
        return latest

    def await_peers(self, count: int, timeout_s: float = 30.0) -> None:
        """Peer mode: wait until this session has a direct link to ``count`` peers.

        A peer mesh routes a message only over direct links (the router does not
        forward between peers), so a process that goes live before its links are up
        loses what is published to it meanwhile; TimeoutError if they never come.
        """
        started = time.monotonic()
        shown = started
        while (linked := len(list(self.session.info.peers_zid()))) < count:
            now = time.monotonic()
            if now - started > timeout_s:
                raise TimeoutError(f"linked to {linked} of {count} peers within {timeout_s:.0f} s")
            if now - shown > 5.0:
                log.warning("linked to %d of %d peers after %.0f s", linked, count, now - started)
                shown = now
            time.sleep(0.02)

    # --- liveliness and queries ---------------------------------------------------

    def go_live(self, key: str, peers: int = 0) -> None:
        """Declare this process's liveliness token ``key``, once linked to ``peers`` peers."""
        self.await_peers(peers)
        self.declare_token(key)

    def declare_token(self, key: str) -> None:
        """A liveliness token: peers see this process appear, and see it die."""
        self._tokens.append(self.session.liveliness().declare_token(key))

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        """Call ``on_change(key, alive)`` for every token matching ``key_expr`` (history included)."""

        def deliver(sample: zenoh.Sample) -> None:
            with self.lock:
                if self._closed:
                    return
                on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._subscriptions.append(
            ZenohSubscription(self.session.liveliness().declare_subscriber(key_expr, deliver, history=True))
        )

    def token_present(self, key_expr: str, timeout_s: float = 1.0) -> bool:
        """Whether a liveliness token matches ``key_expr``, by zenoh's liveliness query (False
        once this bus is closed)."""
        if self._closed:
            return False
        try:
            return any(reply.ok is not None for reply in self.session.liveliness().get(key_expr, timeout=timeout_s))
        except zenoh.ZError:  # the session closed meanwhile
            return False

    def await_gone(self, key_expr: str, timeout_s: float) -> bool:
        """Wait until no liveliness token matches ``key_expr``; False if one is still there
        after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while any(reply.ok is not None for reply in self.session.liveliness().get(key_expr, timeout=1.0)):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def serve(self, key: str, payload: Callable[[], bytes]) -> None:
        """Answer queries on ``key`` with ``payload()`` (e.g. run/config)."""

        def reply(query: zenoh.Query) -> None:
            query.reply(key, payload())

        self._subscriptions.append(ZenohSubscription(self.session.declare_queryable(key, reply)))

    def fetch(self, key: str, timeout_s: float = 10.0) -> bytes:
        """The first reply to a query on ``key``, retried until ``timeout_s``; TimeoutError if none."""
        deadline = time.monotonic() + timeout_s
        while True:
            for reply in self.session.get(key, timeout=min(1.0, timeout_s)):
                if reply.ok is not None:
                    data: bytes = reply.ok.payload.to_bytes()
                    return data
            if time.monotonic() > deadline:
                raise TimeoutError(f"no reply on {key} within {timeout_s} s: is the supervisor up?")
            time.sleep(0.05)

    def close(self) -> None:
        """Undeclare everything and close the session; no callback runs after this."""
        with self.lock:
            if self._closed:
                return
            self._closed = True
        for subscription in self._subscriptions:
            subscription.undeclare()
        for token in self._tokens:
            with contextlib.suppress(zenoh.ZError):
                token.undeclare()
        for publisher in self._publishers.values():
            with contextlib.suppress(zenoh.ZError):
                publisher.undeclare()
        try:
            self.session.close()  # type: ignore[no-untyped-call]
        except zenoh.ZError as error:  # e.g. "close operation timed out" on a saturated machine:
            # the process is leaving anyway, and its links die with it
            log.warning("zenoh session close: %s", error)
