"""The Python API behind ``import formations``: load, change, run, drive and open runs.

``formations/__init__.py`` re-exports these names and nothing else; docs/api.md documents
them and the versioning they follow.  The command line (deploy/cli.py) runs, reports and
drives runs through these same functions.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import tomli_w

from deploy.deployment import Deployment
from deploy.live import LiveRun
from deploy.live_inprocess import InProcessLiveRun
from deploy.netns import NetworkNamespaces
from deploy.pki import Authority
from deploy.results import Result, from_recording, from_truth
from deploy.runconfig import phase_specs, scenario_params
from deploy.runner import run_scenario
from deploy.scenario import Scenario, ScenarioError, load_scenario, paper_scenarios, parse_scenario
from deploy.supervisor import run_distributed

API_VERSION = "1.2.0"
"""The version of this API (semantic versioning, docs/api.md), apart from the package's."""

MODES = ("inprocess", "lockstep", "realtime")


def load(source: str | Path | Mapping[str, Any] | Scenario, **changes: Any) -> Scenario:
    """A validated scenario from a name in scenarios/, a TOML file, a dict shaped like one, or a
    Scenario; ``changes`` as ``Scenario.with_``. Raises ScenarioError (the CLI's message)."""
    if isinstance(source, Scenario):
        scenario = source
    elif isinstance(source, Mapping):
        try:
            text = tomli_w.dumps(dict(source))
        except (TypeError, ValueError) as error:
            raise ScenarioError(f"<scenario dict>: not a TOML document ({error}): see docs/scenarios.md") from None
        scenario = parse_scenario(text, None)
    else:
        scenario = load_scenario(str(source))
    return scenario.with_(**changes) if changes else scenario


def _scenario(scenario: Scenario | str | Path | Mapping[str, Any]) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load(scenario)


def run(
    scenario: Scenario | str | Path | Mapping[str, Any],
    *,
    mode: str = "inprocess",
    out: str | Path | None = None,
    record: bool = True,
    paper_literal: bool = False,
    secure: bool = True,
    topology: str = "auto",
    progress: Callable[[int, int], None] | None = None,
    live_port: int | None = None,
    connect: Sequence[str] = (),
    extra_args: dict[str, list[str]] | None = None,
    netns_loss: float | None = None,
    authority: Authority | None = None,
    deployment: Deployment | None = None,
    testbed: NetworkNamespaces | None = None,
    announce: Callable[[str], None] | None = None,
    quiet: bool = False,
    spare_robots: int = 2,
) -> Result:
    """Run a scenario to its end and measure it: ``mode`` inprocess (one process,
    deterministic), lockstep or realtime (one OS process per robot, over Zenoh). ``out``: the
    MCAP (default runs/<scenario>-<time>.mcap); ``record=False`` (inprocess only) measures
    without one. ``spare_robots``: distributed, how many robots ``formations ctl RUN add`` may add
    (their identities and access-control rules are made at the start). The other options are
    ``formations run``'s (docs/api.md)."""
    scenario = _scenario(scenario)
    if mode not in MODES:
        raise ScenarioError(f"mode: one of {', '.join(MODES)}, got {mode!r}")
    if not record and mode != "inprocess":
        raise ScenarioError(
            "record=False works with mode='inprocess' only: a distributed run is measured from its recording"
        )
    params = scenario_params(scenario, paper_literal)
    path = None if out is None else Path(out)
    if mode == "inprocess":
        done = run_scenario(
            scenario,
            params,
            mode=mode,
            out=path,
            record=record,
            paper_literal=paper_literal,
            progress=progress,
            live_port=live_port,
        )
        if done.out is None:
            assert done.truth is not None
            radii = [r.radius for r in scenario.robots]
            return from_truth(done.summary, done.truth, phase_specs(scenario), radii, scenario.dt)
        return from_recording(done.out, done.summary)
    done = run_distributed(
        scenario,
        params,
        mode=mode,
        out=path,
        connect=connect,
        paper_literal=paper_literal,
        extra_args=extra_args,
        progress=progress,
        topology=topology,
        announce=announce,
        quiet=quiet,
        netns_loss=netns_loss,
        secure=secure,
        authority=authority,
        deployment=deployment,
        testbed=testbed,
        spare_robots=spare_robots,
    )
    assert done.out is not None
    return from_recording(done.out, done.summary)


def start(
    scenario: Scenario | str | Path | Mapping[str, Any],
    *,
    mode: str = "lockstep",
    out: str | Path | None = None,
    paper_literal: bool = False,
    secure: bool = True,
    authority: Authority | None = None,
    speed: float = 1.0,
    announce: Callable[[str], None] | None = None,
    spare_robots: int = 2,
) -> LiveRun | InProcessLiveRun:
    """A run to drive from this script (deploy/live.py); use it as ``with start(...) as run``.
    Lockstep (and inprocess, deploy/live_inprocess.py) holds before tick 0 until ``run.step``
    or ``run.wait_until``; realtime runs at ``speed`` sim seconds per wall second.
    ``spare_robots``: lockstep and realtime, how many robots ``run.add_robot`` may add (their
    identities and access-control rules are made at the start)."""
    scenario = _scenario(scenario)
    if mode == "inprocess":
        return InProcessLiveRun(
            scenario, scenario_params(scenario, paper_literal), None if out is None else Path(out), paper_literal
        )
    return LiveRun(
        scenario,
        scenario_params(scenario, paper_literal),
        mode,
        None if out is None else Path(out),
        paper_literal=paper_literal,
        secure=secure,
        authority=authority,
        speed=speed,
        announce=announce,
        spare_robots=spare_robots,
    )


def open(path: str | Path) -> Result:  # noqa: A001 - formations.open, as in the docs
    """The result of a recorded run (also of a file cut off by a crash): RecordingError if the
    file is not a recording of this project."""
    return from_recording(Path(path))


def scenarios() -> list[str]:
    """The names of the scenarios shipped in scenarios/."""
    return paper_scenarios()


__all__ = ["API_VERSION", "load", "open", "run", "scenarios", "start"]
