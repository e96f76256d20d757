"""The Bus interface that every node is written against, and the in-process Bus.

Nodes publish bytes on keys and subscribe to key expressions with a callback
``callback(key, payload)``.  The in-process Bus delivers in FIFO order when
``pump`` is called, so a run on it is deterministic: it is both the reference
run (design.md section 4) and the unit-test double for every node.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Protocol

import zenoh

Callback = Callable[[str, bytes], None]


class Subscription(Protocol):
    def undeclare(self) -> None:
        """Stop delivering to this subscription."""


class Bus(Protocol):
    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` to every subscription whose expression matches ``key``."""

    def subscribe(self, key_expr: str, callback: Callback) -> Subscription:
        """Call ``callback(key, payload)`` for every message on a matching key."""

    def close(self) -> None:
        """Release the bus; no callback runs after this returns."""

    def has_subscribers(self, key: str) -> bool:
        """Whether anything would receive a message published on ``key`` (to skip unobserved work)."""

    def advertise(self, key: str) -> None:
        """Declare that this process will publish on ``key``, before its first message: the
        routes are then in place when the run starts, not built on its first tick."""


class _InProcessSubscription:
    def __init__(self, bus: InProcessBus, key_expr: str, callback: Callback) -> None:
        self.key_expr = key_expr
        self.callback = callback
        self._bus = bus
        self.active = True

    def undeclare(self) -> None:
        if self.active:
            self.active = False
            self._bus._remove(self)


class InProcessBus:
    """A deterministic bus inside one process: messages queue until ``pump``.

    Key expressions follow Zenoh's rules (``*`` one chunk, ``**`` any number);
    matching is Zenoh's own ``KeyExpr.intersects``, cached per key.
    """

    def __init__(self) -> None:
        self._subscriptions: list[_InProcessSubscription] = []
        self._routes: dict[str, list[_InProcessSubscription]] = {}
        self._queue: deque[tuple[str, bytes]] = deque()
        self.delivered = 0

    def publish(self, key: str, payload: bytes) -> None:
        self._queue.append((key, payload))

    def subscribe(self, key_expr: str, callback: Callback) -> _InProcessSubscription:
        zenoh.KeyExpr(key_expr)  # raises on an invalid expression
        subscription = _InProcessSubscription(self, key_expr, callback)
        self._subscriptions.append(subscription)
        self._routes.clear()
        return subscription

    def _remove(self, subscription: _InProcessSubscription) -> None:
        self._subscriptions.remove(subscription)
        self._routes.clear()

    def _route(self, key: str) -> list[_InProcessSubscription]:
        route = self._routes.get(key)
        if route is None:
            target = zenoh.KeyExpr(key)
            route = [
                s for s in self._subscriptions if s.key_expr == key or zenoh.KeyExpr(s.key_expr).intersects(target)
            ]
            self._routes[key] = route
        return route

    def pump(self) -> int:
        """Deliver queued messages (and those they cause) until none is left."""
        count = 0
        while self._queue:
            key, payload = self._queue.popleft()
            for subscription in tuple(self._route(key)):
                if subscription.active:
                    subscription.callback(key, payload)
                    count += 1
        self.delivered += count
        return count

    def has_subscribers(self, key: str) -> bool:
        return bool(self._route(key))

    def advertise(self, key: str) -> None:
        """Nothing to prepare in one process."""

    @property
    def pending(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        for subscription in list(self._subscriptions):
            subscription.undeclare()
        self._queue.clear()
