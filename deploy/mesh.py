"""The run's topology: a peer mesh or a router, and each peer's place in a configured mesh."""

from __future__ import annotations

from protocol.transport import free_tcp_endpoint

PEER_MAX_ROBOTS = 16
"""Topology "auto": a peer mesh up to this many robots, a router above. Measured here (lockstep,
ticks/s): 6 robots peer 479-530 against router 420-439, 16 robots peer 199-218 against router
183-189; realtime 20 Hz, 32 robots: both hold it, the mesh on 1.09 cores against 0.70; 64
robots: the router holds it, the mesh does not (17.4 ticks/s)."""


def resolve_topology(topology: str, robots: int, netns: bool, process_faults: bool = False) -> str:
    """``auto`` -> ``peer`` for up to PEER_MAX_ROBOTS robots without process faults, else
    ``router``; network namespaces always use the router on their bridge.

    Process faults take the router: a frozen or restarted peer must re-link to every other,
    and in one of 5 runs of column-freeze as a mesh robot 1 was seen back 9 s after its
    resume and the column never re-formed (over the router it always does)."""
    if topology not in ("auto", "router", "peer"):
        raise ValueError(f"topology must be 'auto', 'router' or 'peer', got {topology!r}")
    if netns:
        return "router"
    if topology == "auto":
        return "peer" if robots <= PEER_MAX_ROBOTS and not process_faults else "router"
    return topology


class MeshPlan:
    """Each peer's listen endpoint, in the order the peers start."""

    def __init__(self, protocol: str) -> None:
        self.protocol = protocol
        self._endpoints: dict[str, str] = {}

    def links(self, name: str) -> list[str]:
        """A peer's place in a configured mesh: it listens on its own endpoint and connects to
        every peer started before it, so each pair has one link, made once (the router idles).

        Found by gossip instead, some pair of peers failed to link in 4 of 12 runs of 6 robots
        (each side waiting for the other), and the mesh routes only over direct links."""
        if name not in self._endpoints:  # a restarted agent keeps its endpoint
            self._endpoints[name] = free_tcp_endpoint(protocol=self.protocol)
        own = self._endpoints[name]
        names = list(self._endpoints)
        earlier = [self._endpoints[other] for other in names[: names.index(name)]]
        return ["--no-gossip", "--listen", own, *[a for e in earlier for a in ("--connect", e)]]
