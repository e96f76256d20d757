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
            raise ValueError(
                f"run name {self.run!r} must be non-empty and contain none of / * $ ? #"
            )

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run}"

    def everything(self) -> str:
        """Every key of the run (the recorder's subscription)."""
        return f"{self.prefix}/**"

    def tick(self) -> str:
        return f"{self.prefix}/world/tick"

    def truth(self) -> str:
        return f"{self.prefix}/world/truth"

    def world_map(self) -> str:
        return f"{self.prefix}/world/map"

    def sense(self, robot: int) -> str:
        return f"{self.prefix}/robot/{robot}/sense"

    def state(self, robot: int) -> str:
        return f"{self.prefix}/robot/{robot}/state"

    def cmd(self, robot: int) -> str:
        return f"{self.prefix}/robot/{robot}/cmd"

    def cmd_all(self) -> str:
        return f"{self.prefix}/robot/*/cmd"

    def diag(self, robot: int) -> str:
        return f"{self.prefix}/robot/{robot}/diag"

    def team_command(self) -> str:
        return f"{self.prefix}/team/command"

    def run_config(self) -> str:
        return f"{self.prefix}/run/config"

    def control(self) -> str:
        return f"{self.prefix}/run/control"

    def event(self) -> str:
        return f"{self.prefix}/run/event"

    def alive(self, role: str, ident: int | str = "") -> str:
        suffix = f"/{ident}" if ident != "" else ""
        return f"{self.prefix}/alive/{role}{suffix}"

    def robot_of(self, key: str) -> int:
        """The robot id in a ``robot/<id>/...`` key; ValueError if there is none."""
        parts = key.split("/")
        try:
            return int(parts[parts.index("robot") + 1])
        except (ValueError, IndexError):
            raise ValueError(f"key {key!r} names no robot") from None
