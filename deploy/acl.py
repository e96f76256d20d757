"""Who may say what (design.md 3.1), as zenoh's ``access_control`` configuration.

Default deny.  Subjects are the common names of the run's certificates
(deploy/pki.py).  zenoh enforces the policy in the session that receives a
message, so every session of a run carries the same policy: the router and
every peer of a mesh alike.

Ingress, per role:

- ``robot-<id>`` puts ``robot/<id>/{state,cmd,diag,event}`` and declares the token
  ``alive/robot/<id>``; it subscribes to its own ``sense``, to any robot's
  ``state`` (its leader changes), to ``team/command`` and ``run/control``, watches
  ``alive/robot/*``, queries ``run/config``.
- ``world`` puts ``world/tick``, ``world/truth``, ``world/map``, ``robot/*/sense`` and
  ``run/control`` (its hold and its end), declares ``alive/world``; it subscribes
  to ``robot/*/cmd``, ``team/command``, ``run/control``.
- ``recorder`` declares ``alive/recorder`` and subscribes to everything of the run.
- ``supervisor`` is the run's router: it forwards what the others may say, and
  itself says ``team/command``, ``run/control`` (start, go), ``run/event`` and
  answers ``run/config``.  Its session polices every client's and peer's
  ingress, so what it forwards has passed the policy.

Egress is allowed to every member of the run (only they can connect), on the
run's keys only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from deploy.pki import role_of_robot
from protocol.keys import Keys

LIVELINESS_WATCH = ["declare_liveliness_subscriber", "liveliness_query"]
EVERY_MESSAGE = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]


def _rule(rule_id: str, messages: Sequence[str], key_exprs: Sequence[str], flow: str = "ingress") -> dict[str, Any]:
    return {"id": rule_id, "messages": list(messages), "flows": [flow], "permission": "allow",
            "key_exprs": list(key_exprs)}


def _common(keys: Keys, rid: str) -> list[dict[str, Any]]:
    """What every process of the run does: fetch the configuration, watch liveliness."""
    return [
        _rule(f"{rid}-config", ["query"], [keys.run_config()]),
        _rule(f"{rid}-watch", LIVELINESS_WATCH, [keys.alive("**")]),
        _rule(f"{rid}-replies", ["reply"], [keys.alive("**")]),
    ]


def robot_rules(keys: Keys, robot: int) -> list[dict[str, Any]]:
    rid = role_of_robot(robot)
    return [
        _rule(f"{rid}-says", ["put"], [keys.state(robot), keys.cmd(robot), keys.diag(robot),
                                       keys.robot_event(robot)]),
        _rule(f"{rid}-token", ["liveliness_token"], [keys.alive("robot", robot)]),
        _rule(f"{rid}-hears", ["declare_subscriber"], [
            keys.sense(robot), keys.state("*"), keys.team_command(), keys.control()]),
        *_common(keys, rid),
    ]


def world_rules(keys: Keys) -> list[dict[str, Any]]:
    return [
        _rule("world-says", ["put"], [keys.tick(), keys.truth(), keys.world_map(), keys.sense("*"),
                                      keys.control()]),
        _rule("world-token", ["liveliness_token"], [keys.alive("world")]),
        _rule("world-hears", ["declare_subscriber"], [keys.cmd_all(), keys.team_command(), keys.control()]),
        *_common(keys, "world"),
    ]


def recorder_rules(keys: Keys) -> list[dict[str, Any]]:
    return [
        _rule("recorder-token", ["liveliness_token"], [keys.alive("recorder")]),
        _rule("recorder-hears", ["declare_subscriber"], [keys.everything()]),
        *_common(keys, "recorder"),
    ]


def supervisor_rules(keys: Keys) -> list[dict[str, Any]]:
    """The supervisor's session is the run's router: it relays every key of the run."""
    return [_rule("supervisor-relays", EVERY_MESSAGE, [keys.everything()])]


def access_control(keys: Keys, robots: Sequence[int]) -> dict[str, Any]:
    """The run's zenoh ``access_control`` object: the same in every session of the run."""
    by_role: dict[str, list[dict[str, Any]]] = {
        "supervisor": supervisor_rules(keys), "world": world_rules(keys),
        "recorder": recorder_rules(keys), **{role_of_robot(r): robot_rules(keys, r) for r in robots}}
    members = list(by_role)
    egress = _rule("members-egress", EVERY_MESSAGE, [keys.everything()], flow="egress")
    rules = [egress, *(rule for role_rules in by_role.values() for rule in role_rules)]
    subjects = [{"id": role, "cert_common_names": [role]} for role in members]
    subjects.append({"id": "members", "cert_common_names": members})
    policies = [{"id": f"{role}-policy", "rules": [r["id"] for r in role_rules], "subjects": [role]}
                for role, role_rules in by_role.items()]
    policies.append({"id": "members-policy", "rules": ["members-egress"], "subjects": ["members"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
