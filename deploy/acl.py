"""Who may say what (design.md 3.1), as zenoh's ``access_control`` configuration.

Default deny.  Subjects are the common names of the run's certificates
(deploy/pki.py).  zenoh enforces the policy in the session that receives a
message, so every session of a run carries the same policy: the router and
every peer of a mesh alike.

Ingress, per role:

- ``robot-<id>`` puts ``robot/<id>/{state,cmd,diag,event}`` and declares the token
  ``alive/robot/<id>``; it subscribes to its own ``sense``, to any robot's
  ``state`` (its leader changes), to ``team/*`` (``team/command``, ``team/link``) and
  ``run/control``, watches
  ``alive/robot/*``, queries ``run/config``.
- ``world`` puts ``world/tick``, ``world/truth``, ``world/map``, ``world/event``, ``robot/*/sense`` and
  ``run/control`` (its hold and its end), declares ``alive/world``; it subscribes
  to ``robot/*/cmd``, ``team/command``, ``run/control``, ``recorder/progress``.
- ``recorder`` puts ``recorder/progress``, declares ``alive/recorder`` and subscribes to
  everything of the run.
- ``ctl`` (``formations ctl``, with the identity the supervisor makes for it) queries
  ``run/ctl`` and does nothing else; the supervisor answers it.
- ``supervisor`` is the run's router: it forwards what the others may say, and
  itself says ``team/command``, ``team/link`` (live link faults), ``run/control`` (start,
  go), ``run/event`` and
  answers ``run/config``.  Its session polices every client's and peer's
  ingress, so what it forwards has passed the policy.

What a stopped process must not lose goes through zenoh-ext's cache and recovery
(protocol/zenoh_bus.py ``keep``, ``recover``), each with its own key expressions under an
``@adv`` chunk, which the run's wildcard does not match: the publisher of a kept key
(``kept``: the world's ``world/truth`` and ``robot/<id>/sense``, a robot's ``robot/<id>/cmd``,
the recorder's ``recorder/progress``) puts its heartbeat on and declares its cache's
queryable on ``<key>/@adv/pub/*/*/_`` and replies on ``<key>``; the subscriber of a
recovered key expression (``recovered``: the recorder's truths, the world's commands and
progress, a robot's own sense) subscribes to the heartbeats and queries the caches on
``<key expr>/@adv/**``.  zenoh-ext's liveliness-based detection of publishers and
subscribers is not used, and no liveliness token or watch under ``@adv`` is allowed.

Egress is allowed to every member of the run (only they can connect), on the
run's keys only.

Puts and tokens, the messages of every tick, are matched against exact keys
(zenoh matches those faster than wildcards); declarations and queries, made once,
against the run's wildcard.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from deploy.pki import CTL_ROLE, role_of_robot
from protocol.keys import Keys

LIVELINESS_WATCH = ["declare_liveliness_subscriber", "liveliness_query"]
SAYING = ["put", "liveliness_token"]
DECLARING = [
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


def _rule(rule_id: str, messages: Sequence[str], key_exprs: Sequence[str], flow: str = "ingress") -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": list(messages),
        "flows": [flow],
        "permission": "allow",
        "key_exprs": list(key_exprs),
    }


def _common(keys: Keys, rid: str) -> list[dict[str, Any]]:
    """What every process of the run does: fetch the configuration, watch liveliness."""
    return [
        _rule(f"{rid}-config", ["query"], [keys.run_config()]),
        _rule(f"{rid}-watch", LIVELINESS_WATCH, [keys.alive("**")]),
        _rule(f"{rid}-replies", ["reply"], [keys.alive("**")]),
    ]


def _recovery(
    keys: Keys, rid: str, kept: Sequence[str], recovered: Sequence[str], flow: str = "ingress"
) -> list[dict[str, Any]]:
    """zenoh-ext's recovery (protocol/zenoh_bus.py ``keep``, ``recover``): the cache's queryable,
    heartbeat and replies of the ``kept`` keys; the heartbeat subscriber and cache queries of
    the ``recovered`` key expressions."""
    rules = []
    if kept:
        rules += [
            _rule(f"{rid}-keeps", ["put", "declare_queryable"], [keys.kept(k) for k in kept], flow),
            _rule(f"{rid}-replays", ["reply"], list(kept), flow),
        ]
    if recovered:
        rules.append(
            _rule(f"{rid}-recovers", ["declare_subscriber", "query"], [keys.recovering(k) for k in recovered], flow)
        )
    return rules


def robot_rules(keys: Keys, robot: int) -> list[dict[str, Any]]:
    rid = role_of_robot(robot)
    return [
        _rule(f"{rid}-says", ["put"], [keys.state(robot), keys.cmd(robot), keys.diag(robot), keys.robot_event(robot)]),
        _rule(f"{rid}-token", ["liveliness_token"], [keys.alive("robot", robot)]),
        _rule(
            f"{rid}-hears",
            ["declare_subscriber"],
            [keys.sense(robot), keys.state("*"), keys.team(), keys.control()],
        ),
        *_recovery(keys, rid, [keys.cmd(robot)], [keys.sense(robot)]),
        *_common(keys, rid),
    ]


def world_rules(keys: Keys, robots: Sequence[int]) -> list[dict[str, Any]]:
    return [
        _rule(
            "world-says",
            ["put"],
            [keys.tick(), keys.truth(), keys.world_map(), keys.control(), keys.world_event(), *map(keys.sense, robots)],
        ),
        _rule("world-token", ["liveliness_token"], [keys.alive("world")]),
        _rule(
            "world-hears",
            ["declare_subscriber"],
            [keys.cmd_all(), keys.team_command(), keys.control(), keys.progress()],
        ),
        *_recovery(keys, "world", [keys.truth(), *map(keys.sense, robots)], [keys.cmd_all(), keys.progress()]),
        *_common(keys, "world"),
    ]


def recorder_rules(keys: Keys) -> list[dict[str, Any]]:
    return [
        _rule("recorder-says", ["put"], [keys.progress()]),
        _rule("recorder-token", ["liveliness_token"], [keys.alive("recorder")]),
        _rule("recorder-hears", ["declare_subscriber"], [keys.everything()]),
        *_recovery(keys, "recorder", [keys.progress()], [keys.truth()]),
        *_common(keys, "recorder"),
    ]


def ctl_rules(keys: Keys) -> list[dict[str, Any]]:
    """``formations ctl``: it asks the supervisor on ``run/ctl``, and nothing else."""
    return [_rule("ctl-asks", ["query"], [keys.ctl()])]


def spoken(keys: Keys, robots: Sequence[int]) -> list[str]:
    """Every key that is put or declared as a token in a run with these robots."""
    per_robot = [
        f(r)
        for r in robots
        for f in (keys.sense, keys.state, keys.cmd, keys.diag, keys.robot_event, lambda r: keys.alive("robot", r))
    ]
    return [
        keys.tick(),
        keys.truth(),
        keys.world_map(),
        keys.team_command(),
        keys.team_link(),
        keys.control(),
        keys.event(),
        keys.world_event(),
        keys.progress(),
        keys.alive("world"),
        keys.alive("recorder"),
        *per_robot,
    ]


def kept(keys: Keys, robots: Sequence[int]) -> list[str]:
    """Every key published with zenoh-ext's cache (``keep``): what a process stopped for a few
    seconds must not lose, the world's truths and senses, the commands, the recorder's progress."""
    return [keys.truth(), keys.progress(), *map(keys.sense, robots), *map(keys.cmd, robots)]


def recovered(keys: Keys) -> list[str]:
    """Every key expression subscribed to with zenoh-ext's recovery (``recover``)."""
    return [keys.truth(), keys.progress(), keys.cmd_all(), keys.sense("*")]


def relay_rules(rid: str, keys: Keys, robots: Sequence[int], flow: str = "ingress") -> list[dict[str, Any]]:
    """Everything of the run: what a router forwards (and what members may be sent)."""
    return [
        _rule(f"{rid}-says", SAYING, spoken(keys, robots), flow),
        _rule(f"{rid}-declares", DECLARING, [keys.everything()], flow),
        *_recovery(keys, rid, kept(keys, robots), recovered(keys), flow),
    ]


def access_control(keys: Keys, robots: Sequence[int], routers: Sequence[str] = ()) -> dict[str, Any]:
    """The run's zenoh ``access_control`` object: the same in every session of the run.
    ``routers``: the roles of the hosts' routers of a deployed run, which relay like the
    supervisor's."""
    by_role: dict[str, list[dict[str, Any]]] = {
        "supervisor": relay_rules("supervisor", keys, robots),
        **{router: relay_rules(router, keys, robots) for router in routers},
        "world": world_rules(keys, robots),
        "recorder": recorder_rules(keys),
        **{role_of_robot(r): robot_rules(keys, r) for r in robots},
        CTL_ROLE: ctl_rules(keys),
    }
    members = list(by_role)
    egress = relay_rules("members-egress", keys, robots, flow="egress")
    rules = [*egress, *(rule for role_rules in by_role.values() for rule in role_rules)]
    subjects = [{"id": role, "cert_common_names": [role]} for role in members]
    subjects.append({"id": "members", "cert_common_names": members})
    policies = [
        {"id": f"{role}-policy", "rules": [r["id"] for r in role_rules], "subjects": [role]}
        for role, role_rules in by_role.items()
    ]
    policies.append({"id": "members-policy", "rules": [r["id"] for r in egress], "subjects": ["members"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
