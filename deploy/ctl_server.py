"""The supervisor's side of ``formations ctl``: live actions asked for on ``run/ctl``.

The supervisor answers queries on ``run/ctl`` (its JSON request: deploy/live_actions.py's
``action_from_request``) once the action is applied, and writes the run's state file,
``<recording>.run.json`` (owner-only), which tells ``formations ctl`` where the run is: its
name, the router's endpoint and, in a secure run, the directory of the identity the
supervisor made for ``ctl`` (role ``ctl``: it may ask on ``run/ctl`` and nothing else,
deploy/acl.py).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from deploy.live_actions import LiveAction, action_from_request
from deploy.pki import CTL_ROLE
from deploy.scenario import ScenarioError
from protocol.zenoh_bus import ZenohSubscription

if TYPE_CHECKING:
    from deploy.supervisor import Supervisor

STATE_SUFFIX = ".run.json"


def state_path(recording: Path) -> Path:
    """Where a run recording to ``recording`` writes its state file."""
    return recording.with_name(recording.name + STATE_SUFFIX)


def _answer(query: Any, reply: dict[str, Any]) -> None:
    try:
        query.reply(str(query.key_expr), json.dumps(reply).encode())
    finally:
        query.drop()


class CtlServer:
    """Answers ``run/ctl`` for one supervisor; ``close`` removes the state file."""

    def __init__(self, supervisor: Supervisor) -> None:
        self.supervisor = supervisor
        self.path = state_path(supervisor.out)
        robots = [r.id for r in supervisor.scenario.robots]
        self._robots, self._radius = robots, supervisor.scenario.robots[0].radius
        self._queryable = ZenohSubscription(
            supervisor.bus.session.declare_queryable(supervisor.keys.ctl(), self._on_query)
        )
        keys = supervisor.identities.directory(CTL_ROLE) if supervisor.identities is not None else None
        state = {
            "run": supervisor.run,
            "endpoints": supervisor.endpoints,
            "keys": None if keys is None else str(keys),
            "pid": os.getpid(),
            "mode": supervisor.mode,
        }
        descriptor = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "w") as stream:
            json.dump(state, stream)

    def _on_query(self, query: Any) -> None:
        sup = self.supervisor
        try:
            request = json.loads(query.payload.to_bytes() if query.payload is not None else b"{}")
            if not isinstance(request, dict):
                raise ScenarioError("a request is a JSON object")
            if request.get("action") == "status":
                _answer(query, {"ok": True, "tick": sup.tick, "t_s": round(sup.tick * sup.config.dt, 9)})
                return
            action = action_from_request(request, self._robots, self._radius)
            if request.get("at_s") is not None:
                action.at_tick = self._at_tick(float(request["at_s"]))
        except (ScenarioError, ValueError) as error:
            _answer(query, {"ok": False, "error": str(error)})
            return

        def done(applied: LiveAction) -> None:
            if applied.error is not None:
                _answer(query, {"ok": False, "error": f"{applied.describe()}: {applied.error}"})
            else:
                _answer(query, {"ok": True, "t_s": applied.t_s, "text": applied.describe()})

        action.on_done = done
        with sup.changed:
            sup.actions.append(action)
            sup.changed.notify_all()

    def _at_tick(self, at_s: float) -> int:
        """The tick of ``--at``: the hold before it is where the action is applied."""
        sup = self.supervisor
        if sup.mode != "lockstep":
            raise ScenarioError("--at: for lockstep runs (a realtime run's clock does not hold)")
        tick = sup.scenario.tick_of(at_s)
        if not 0 < tick <= sup.scenario.ticks:
            raise ScenarioError(
                f"--at {at_s:g}: the run's ticks are 1 to {sup.scenario.ticks} (dt {sup.config.dt:g} s)"
            )
        if tick <= sup.tick:
            now_s = sup.tick * sup.config.dt
            raise ScenarioError(
                f"--at {at_s:g}: t = {at_s:g} s is past: the run is at t = {now_s:g} s; give a later --at"
            )
        return tick

    def close(self) -> None:
        self._queryable.undeclare()
        self.path.unlink(missing_ok=True)
