"""Changing a scenario in code: keyword changes turned into overrides of its file's fields.

``edit(scenario, robots=6, formation="column")`` is the scenario validated again, in one pass,
with its text, the overrides it was made with and these: a bad value raises the ScenarioError the file
would, naming ``with_(KEYWORD=...)`` as its origin (docs/api.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from deploy.scenario import Override, Scenario, ScenarioError, parse_scenario

SCALARS = {
    "name": "scenario.name",
    "seed": "scenario.seed",
    "duration_s": "scenario.duration_s",
    "dt": "scenario.dt",
    "robots": "team.count",
    "radius": "team.radius",
    "noise_std_m": "sensors.noise_std_m",
}
"""Keyword -> the field it sets."""

TABLES = {"faults": "fault", "process_faults": "process_fault"}
"""Keyword -> the array of tables it adds to."""

SHAPE = ("relations", "side", "theta_deg", "order")
"""A [[phase]] table's fields that belong to its formation (``formation=`` clears them)."""


def _origin(keyword: str) -> str:
    return f"with_({keyword}=...)"


def _overrides(keyword: str, value: Any) -> list[Override]:
    if keyword in SCALARS:
        return [Override(SCALARS[keyword], value, _origin(keyword))]
    if keyword == "formation":  # the first phase's formation, by name (its shape's fields go)
        return [
            *(Override(f"phase[0].{name}", None, _origin(keyword)) for name in SHAPE),
            Override("phase[0].formation", value, _origin(keyword)),
        ]
    if keyword == "phases":  # every [[phase]] table, replaced
        if isinstance(value, Mapping) or not isinstance(value, Sequence):
            raise ScenarioError(f"{_origin(keyword)}: give a list of [[phase]] tables (dicts), got {value!r}")
        return [Override("phase[]", [dict(table) for table in value], _origin(keyword))]
    if keyword == "start_formation":
        return [
            Override("team.start", None, _origin(keyword)),
            Override("team.start_formation", value, _origin(keyword)),
        ]
    if keyword == "params":
        if not isinstance(value, Mapping):
            raise ScenarioError(f"{_origin(keyword)}: give a mapping of parameter names to values, got {value!r}")
        return [Override(f"params.{name}", v, f"with_(params={{{name!r}: ...}})") for name, v in value.items()]
    if keyword in TABLES:
        if isinstance(value, Mapping) or not isinstance(value, Sequence):
            raise ScenarioError(f"{_origin(keyword)}: give a list of tables (dicts), got {value!r}")
        return [Override(TABLES[keyword], dict(table), _origin(keyword)) for table in value]
    known = sorted([*SCALARS, *TABLES, "formation", "phases", "start_formation", "params"])
    raise ScenarioError(f"with_({keyword}=...): unknown change; known: {', '.join(known)}")


def edit(scenario: Scenario, **changes: Any) -> Scenario:
    """``scenario`` with ``changes``, validated as its file would be: the keywords of SCALARS;
    ``formation`` (the first phase's, by catalogue name); ``phases`` (every [[phase]] table,
    replaced); ``faults`` and ``process_faults`` (tables added to the file's);
    ``start_formation``; ``params`` (a mapping of parameter names to values)."""
    added = [o for keyword, value in changes.items() for o in _overrides(keyword, value)]
    return parse_scenario(scenario.text, scenario.path, [*scenario.overrides, *added])
