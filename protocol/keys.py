"""Key expressions: the only module that spells them (design.md section 3).

Every key lives under ``formations/<run>/``.  A follower subscribes to its own
``robot/<id>/sense`` and to its leader's ``robot/<id>/state`` only, so what an
agent receives per tick does not grow with the team.
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "formations"


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run."""

    run: str

    def __post_init__(self) -> None:
        if not self.run or any(c in self.run for c in "/*$?#"):
            raise ValueError(f"run name {self.run!r} must be non-empty and contain none of / * $ ? #")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run}"

    def everything(self) -> str:
        """Every key of the run."""
        return f"{self.prefix}/**"

    def recorded(self) -> list[str]:
        """The recorder's subscriptions: every key but ``robot/*/sense``, ``robot/*/cmd`` and
        ``robot/*/state``.

        The world is the one source of the senses and the one sink of the commands,
        and its ``world/truth`` carries both (see ``Truth``), the commands with their
        robots' states of the tick (see ``Cmd``), so the recorder gets one message for
        those 3N a tick.  The world's keys are named one by one, so that ``world/truth`` is
        a subscription of its own, which recovers missed truths (recording/process.py).
        """
        return [
            f"{self.prefix}/{part}"
            for part in (
                "world/truth",
                "world/tick",
                "world/map",
                "world/event",
                "team/**",
                "run/**",
                "robot/*/diag",
                "robot/*/event",
            )
        ]

    def topic(self, key: str) -> str:
        """The recording's topic of a key: the key without the run's prefix, from ``/``."""
        head = self.prefix + "/"
        return "/" + (key[len(head) :] if key.startswith(head) else key)

    def tick(self) -> str:
        return f"{self.prefix}/world/tick"

    def truth(self) -> str:
        return f"{self.prefix}/world/truth"

    def progress(self) -> str:
        """The recorder's progress: a ``WorldTick`` of the latest truth it has written (the
        world of a lockstep run keeps within a window of it)."""
        return f"{self.prefix}/recorder/progress"

    def kept(self, key: str) -> str:
        """What zenoh-ext's AdvancedPublisher on ``key`` declares and puts besides ``key``
        (protocol/zenoh_bus.py ``advertise_cached``): its cache's queryable and its heartbeat,
        on ``key/@adv/pub/<zid>/<eid>/_``.  ``**`` never matches an ``@`` chunk, so
        ``everything`` does not include them."""
        return f"{key}/@adv/pub/*/*/_"

    def recovering(self, key: str) -> str:
        """What zenoh-ext's AdvancedSubscriber on ``key`` declares and asks besides ``key``
        (``subscribe_recovering``): its heartbeat subscriber, on ``key/@adv/pub/**``, and its
        queries of a publisher's cache, on ``key/@adv/*/<zid>/<eid>/**``."""
        return f"{key}/@adv/**"

    def world_map(self) -> str:
        return f"{self.prefix}/world/map"

    def sense(self, robot: int | str) -> str:
        return f"{self.prefix}/robot/{robot}/sense"

    def state(self, robot: int | str) -> str:
        return f"{self.prefix}/robot/{robot}/state"

    def cmd(self, robot: int) -> str:
        return f"{self.prefix}/robot/{robot}/cmd"

    def cmd_all(self) -> str:
        return f"{self.prefix}/robot/*/cmd"

    def diag(self, robot: int) -> str:
        return f"{self.prefix}/robot/{robot}/diag"

    def robot_event(self, robot: int) -> str:
        """A robot's own lines for the run's events (its leader lost, ...): on its own key, so
        that access control tells its author apart from the supervisor's ``run/event``."""
        return f"{self.prefix}/robot/{robot}/event"

    def world_event(self) -> str:
        """The world's own lines for the run's events (malformed input): on its own key, like
        ``robot_event``."""
        return f"{self.prefix}/world/event"

    def team_command(self) -> str:
        return f"{self.prefix}/team/command"

    def team(self) -> str:
        """Both of the supervisor's team keys (``team_command``, ``team_link``): an agent's one
        subscription to them."""
        return f"{self.prefix}/team/*"

    def team_link(self) -> str:
        """The run's link faults, changed live (``LinkCommand``): the supervisor alone says it."""
        return f"{self.prefix}/team/link"

    def run_config(self) -> str:
        return f"{self.prefix}/run/config"

    def control(self) -> str:
        return f"{self.prefix}/run/control"

    def event(self) -> str:
        return f"{self.prefix}/run/event"

    def ctl(self) -> str:
        """Live actions from ``formations ctl``: queries the supervisor answers."""
        return f"{self.prefix}/run/ctl"

    def alive(self, role: str, ident: int | str = "") -> str:
        suffix = f"/{ident}" if ident != "" else ""
        return f"{self.prefix}/alive/{role}{suffix}"
