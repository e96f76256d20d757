"""From a scenario to what travels on the bus: the run config and the command schedule."""

from __future__ import annotations

from agents.params import Params
from deploy.scenario import Scenario
from protocol.messages import RunConfig, TeamCommand
from recording.metrics import PhaseSpec


def run_config(scenario: Scenario, run: str, params: Params, metadata: dict[str, str] | None = None) -> RunConfig:
    """The run's configuration; its dt, speeds and parameters are one set, ``params``'s."""
    if params.dt != scenario.dt:
        raise ValueError(
            f"params.dt {params.dt} is not the scenario's dt {scenario.dt}: "
            "override dt through the scenario (deploy.scenario.Override)"
        )
    first = scenario.phases[0]
    return RunConfig(
        faults=list(scenario.faults),
        scenario_text=scenario.text,
        metadata=metadata or {},
        run=run,
        scenario=scenario.name,
        seed=scenario.seed,
        dt=params.dt,
        robots=list(scenario.robots),
        relations=list(first.relations),
        formation=first.formation,
        target=first.target or scenario.target,
        sensors=scenario.sensors,
        world=scenario.world,
        v_max=params.v_max,
        v_min=params.v_min,
        omega_max=params.omega_max,
        params=params.as_dict(),
        hold_ticks=sorted({scenario.tick_of(f.at_s) for f in scenario.process_faults}),
    )


def schedule(scenario: Scenario) -> list[TeamCommand]:
    """One team command per phase after the first, effective at the phase's tick."""
    return [
        TeamCommand(
            seq=k,
            tick=scenario.tick_of(phase.at_s),
            t_s=phase.at_s,
            formation=phase.formation,
            relations=list(phase.relations),
            target=phase.target,
        )
        for k, phase in enumerate(scenario.phases)
        if k > 0
    ]


def phase_specs(scenario: Scenario) -> list[PhaseSpec]:
    return [
        PhaseSpec(
            start_tick=scenario.tick_of(p.at_s),
            formation=p.formation,
            relations=p.relations,
            converge_within_s=p.converge_within_s,
            hold_s=p.hold_s,
            tolerance=p.tolerance,
            command=k,
            counts=p.judged,
        )
        for k, p in enumerate(scenario.phases)
    ]


def scenario_params(
    scenario: Scenario, paper_literal: bool = False, overrides: dict[str, float | bool] | None = None
) -> Params:
    """The parameter table for a scenario: defaults, the scenario's [params], then overrides.

    dt is the scenario's (``--set dt=...`` overrides it there, so that ticks, phases and the
    dynamics share one value); values derived from dt (beta_1) follow it.
    """
    if overrides and "dt" in overrides:
        raise ValueError("dt is the scenario's field: override it with deploy.scenario.Override")
    params = Params(dt=scenario.dt).with_overrides(scenario.params)
    if paper_literal:
        params = params.paper_literal()
    return params.with_overrides(overrides or {})
