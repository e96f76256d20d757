"""The parameter table: every constant of the dynamics, with symbol, unit and default.

Defaults are design.md section 5.1's constants that worked, with the
corrections C1-C23 on (docs/dynamics.md).  ``paper_literal`` turns them off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any


def _p(default: float | bool | None, symbol: str, unit: str, doc: str) -> Any:
    return field(default=default, metadata={"symbol": symbol, "unit": unit, "doc": doc})


CORRECTIONS = (
    "c1_leader_masking",
    "c2_obstacle_speed_cap",
    "c3_line_along_track",
    "c4_line_side",
    "c5_continuous_column_speed",
    "c6_yielding",
    "c7_give_way",
    "c8_teammate_places",
    "c9_line_homing",
    "c10_safety_gap",
    "c11_pass_behind",
    "c12_relayed_places",
    "c13_time_to_contact_ahead",
    "c14_lag_along_formation",
    "c15_formation_neighbours",
    "c16_closing_speed",
    "c17_formation_speed",
    "c18_travel_heading",
    "c19_leader_acceleration",
    "c20_brake",
    "c21_stand_beside",
    "c22_brake_all_round",
    "c23_line_lead",
)


@dataclass(frozen=True)
class Params:
    """Constants of one robot's dynamics (design.md section 5)."""

    dt: float = _p(0.05, "dt", "s", "integration step (forward Euler, Euler-Maruyama)")
    k_line: float = _p(2.0, "k_i", "1/s", "line attractor strength, eqs. 2-3")
    delta_psi: float = _p(math.pi / 4, "Delta_psi", "rad", "approach/divert offset, eqs. 2-3")
    mu: float = _p(0.1, "mu", "m", "sigmoid width of k_app, eq. 4")
    k_col: float = _p(2.0, "k_col", "1/s", "column attractor strength, eq. 6")
    k_oblique: float = _p(2.0, "k_oblique", "1/s", "oblique attractor strength, eq. 8")
    beta1: float | None = _p(None, "beta_1", "1/s", "force-let strength, eq. 12")
    beta2: float = _p(0.2, "beta_2", "m", "force-let decay length, eq. 12")
    lambda_tar: float = _p(1.0, "lambda_tar", "1/s", "target attractor strength (team leader)")
    q_heading: float = _p(0.005, "Q", "rad^2/s", "heading noise variance, f_stoch of eq. 14")
    q_velocity: float = _p(0.0, "Q_v", "m^2/s^3", "path-velocity noise variance, g_stoch of eq. 15")
    c_v: float = _p(2.0, "c_v", "1/s", "path-velocity relaxation rate, eq. 15")
    t2c: float = _p(2.0, "T_2c", "s", "time to contact for gap keeping, eq. 17")
    t2c_obs: float = _p(2.0, "T_2c,obs", "s", "time to contact with obstacles, eq. 16")
    t2c_tar: float = _p(5.0, "T_2c,tar", "s", "time to contact with the target (team leader)")
    t2c_line: float = _p(5.0, "T_2c,line", "s", "along-track time constant, correction C3")
    v_cruise: float = _p(0.2, "v_cruise", "m/s", "team leader's cruise speed")
    v_max: float = _p(0.3, "v_max", "m/s", "largest path velocity")
    v_min: float = _p(0.0, "v_min", "m/s", "smallest path velocity (negative allows reversing)")
    omega_max: float = _p(2.0, "omega_max", "rad/s", "largest turn rate")
    arrive_radius: float = _p(0.1, "r_arrive", "m", "team leader stops within this of the target")
    mask_tolerance: float = _p(0.03, "epsilon_mask", "m", "C1: tolerance of the predicted hit on the leader")
    leader_timeout_s: float = _p(1.0, "T_lost", "s", "a leader unheard this long is lost")
    reattach_on_leader_loss: bool = _p(True, "", "", "on leader loss follow its leader (else stop)")
    compensate_latency: bool = _p(False, "", "", "extrapolate the leader's state over its age")
    diag_period_s: float = _p(0.2, "", "s", "diagnostics every this long of sim time, and on the last tick")
    c1_leader_masking: bool = _p(True, "C1", "", "column/oblique follower ignores IR returns explained by its leader")
    c2_obstacle_speed_cap: bool = _p(True, "C2", "", "obstacle speed is a cap: min(v_formation, d_min/T_2c,obs)")
    c3_line_along_track: bool = _p(True, "C3", "", "line speed v_j + a/T_2c,line with a the along-track lag")
    c4_line_side: bool = _p(True, "C4", "", "line attractors at psi_d -/+ s*Delta_psi for either side")
    c5_continuous_column_speed: bool = _p(True, "C5", "", "eq. 17 as one continuous branch")
    c6_yielding: bool = _p(True, "C6", "", "obstacle speed also when the formation direction is obstructed")
    c7_give_way: bool = _p(True, "C7", "", "a column/oblique follower not yet behind its (virtual) leader waits")
    give_way_fraction: float = _p(0.5, "a_wait/D", "", "C7: wait while the along-track lead is below this times D")
    c8_teammate_places: bool = _p(
        True, "C8", "", "column/oblique speed ignores team-mates at their places off its path"
    )
    c9_line_homing: bool = _p(True, "C9", "", "a line follower farther than D from its place heads for the place")
    c10_safety_gap: bool = _p(
        True, "C10", "", "no masking hides a return nearer than g_safe; eq. 16 slows to 0 at g_stop"
    )
    c11_pass_behind: bool = _p(
        True, "C11", "", "a homing line follower whose leader stands across its path passes behind it"
    )
    c12_relayed_places: bool = _p(
        True, "C12", "", "a follower far from its place homes on the place laid out from its leader's place"
    )
    c13_time_to_contact_ahead: bool = _p(
        True, "C13", "", "eq. 16's d_min over the obstructions whose range holds the heading, not every return"
    )
    c14_lag_along_formation: bool = _p(
        True, "C14", "", "C3's along-track lag along the formation's heading (C12's relayed place), not the leader's"
    )
    c15_formation_neighbours: bool = _p(
        True, "C15", "", "C8 also for the leader's co-followers; a team-mate at its place: no force-let beyond g_safe"
    )
    c16_closing_speed: bool = _p(
        True, "C16", "", "C10's unmasked gap to the leader from the closing speed v - v_j, not v"
    )
    c17_formation_speed: bool = _p(
        True, "C17", "", "eq. 17 fed the faster of v_j and the relayed place's speed (C12) while no nearer than its gap"
    )
    c18_travel_heading: bool = _p(
        True, "C18", "", "the team leader at its target turns to the heading it travelled with"
    )
    travel_heading_s: float = _p(
        3.0, "tau_travel", "s", "C18: the travel heading's low-pass, over v_cruise times this of path"
    )
    c19_leader_acceleration: bool = _p(
        True, "C19", "", "eq. 17's v_d also leads by a_j / c_v, the leader's acceleration over eq. 15's rate"
    )
    c20_brake: bool = _p(True, "C20", "", "in the obstacle regime the speed is cut at once to c_v (d_min - g_stop)")
    c21_stand_beside: bool = _p(
        True, "C21", "", "a line follower standing at its place as the formation stands faces eq. 3's psi_d, noiseless"
    )
    c22_brake_all_round: bool = _p(
        True, "C22", "", "C20 for every return: the speed toward it, v cos(zeta_s), no more than c_v (d_s - g_stop)"
    )
    c23_line_lead: bool = _p(
        True, "C23", "", "eq. 18's v_d also leads by a_place / c_v, the relayed place's (the formation's) acceleration"
    )
    stand_speed: float = _p(0.005, "v_stand", "m/s", "C21: a relayed place, and eq. 18's v_d, slower than this stand")
    safety_gap: float = _p(0.05, "g_safe", "m", "C10: returns nearer are never masked (C1, C8), and slow eq. 16")
    stop_gap: float = _p(0.01, "g_stop", "m", "C10: eq. 16's speed falls linearly from g_safe to 0 at this gap")
    place_tolerance: float = _p(
        0.05, "epsilon_place", "m", "C8: tolerance of the predicted hit on a team-mate at its place"
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"parameter {f.name} must be finite, got {value}")
        for name in (
            "leader_timeout_s",
            "diag_period_s",
            "dt",
            "k_line",
            "mu",
            "k_col",
            "k_oblique",
            "beta2",
            "c_v",
            "t2c",
            "t2c_obs",
            "t2c_tar",
            "t2c_line",
            "travel_heading_s",
            "v_max",
            "omega_max",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"parameter {name} must be > 0, got {getattr(self, name)}")
        if self.beta1 is not None and not self.beta1 >= 0:
            raise ValueError(f"parameter beta1 must be >= 0, got {self.beta1}")
        for name in (
            "q_heading",
            "q_velocity",
            "lambda_tar",
            "v_cruise",
            "arrive_radius",
            "mask_tolerance",
            "give_way_fraction",
            "place_tolerance",
            "delta_psi",
        ):
            if not getattr(self, name) >= 0:  # also rejects NaN
                raise ValueError(f"parameter {name} must be >= 0, got {getattr(self, name)}")
        if not math.isfinite(self.v_min):
            raise ValueError(f"parameter v_min must be finite, got {self.v_min}")
        if self.v_min > self.v_max:
            raise ValueError(f"v_min {self.v_min} must not exceed v_max {self.v_max}")

    @property
    def beta_1(self) -> float:
        """beta_1 of eq. 12: as set, else 1/(3.5 dt) (design.md section 5.1), so it follows dt."""
        return self.beta1 if self.beta1 is not None else 1.0 / (3.5 * self.dt)

    @property
    def travel_length(self) -> float:
        """C18: the path over which the travel heading is low-passed, v_cruise x tau_travel."""
        return self.v_cruise * self.travel_heading_s

    def paper_literal(self) -> Params:
        """The same constants with every correction C1-C18 off (the paper as written)."""
        return replace(self, **{name: False for name in CORRECTIONS})

    def with_overrides(self, overrides: dict[str, float | bool]) -> Params:
        """A copy with some parameters replaced; unknown names raise KeyError."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise KeyError(unknown[0])
        return replace(self, **overrides)  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, float | bool]:
        """Every parameter that has a value (an unset derived one, such as beta1, is left out)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


def parameter_table() -> list[tuple[str, str, str, str, str]]:
    """(name, paper symbol, unit, default, meaning) for every parameter: the README's table."""
    defaults = Params()

    def shown(value: float | bool | None) -> str:
        if value is None:
            return "1/(3.5 dt)"
        return str(value).lower() if isinstance(value, bool) else f"{value:.6g}"

    return [
        (f.name, f.metadata["symbol"], f.metadata["unit"], shown(getattr(defaults, f.name)), f.metadata["doc"])
        for f in fields(Params)
    ]
