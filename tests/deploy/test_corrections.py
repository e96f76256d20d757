"""Corrections C1-C23 (design.md 5.1, docs/dynamics.md): the literal form fails as stated, the corrected converges.

Each case lives in tests/cases/<case>.toml.  "Literal" is --paper-literal
(every correction off); "corrected" the defaults; "without" the defaults with
only the correction under test off.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from agents.controller import (
    LeaderState,
    Observation,
    SensorModel,
    co_follower_places,
    decide,
    followers_by_leader,
    formation_speed,
    lead_speed,
    line_lead_speed,
    standing_drive,
)
from agents.formations import make_star_a, star_gaps
from agents.params import Params
from agents.sensing import predicted_disc_readings, ray_offsets
from agents.step import (
    AgentParams,
    AgentState,
    StepInputs,
    agent_step,
    follow,
    leader_acceleration,
    place_acceleration,
    receive_liveliness,
    travel_heading,
)
from protocol.messages import Place, Relation, Sense, SensorSpec, State
from recording.metrics import follower_errors, reference_headings
from tests.conftest import CaseRun, run_case


def _gap(poses: np.ndarray, i: int, j: int, radius: float = 0.1) -> np.ndarray:
    result: np.ndarray = np.hypot(*(poses[:, i, :2] - poses[:, j, :2]).T) - 2 * radius
    return result


def test_c1_leader_masking() -> None:
    literal = run_case("c1-column-pair", paper_literal=True)
    # the follower sits in the obstacle regime: the gap settles at v_j * T2c_obs = 0.2 * 2
    assert not literal.phase()["converged"]
    assert abs(_gap(literal.poses, 0, 1)[-400:].mean() - 0.40) < 0.03
    masked = run_case("c1-column-pair", paper_literal=True, c1_leader_masking=True)
    assert masked.phase()["converged"]
    corrected = run_case("c1-column-pair")
    assert corrected.phase()["on_time"]
    assert abs(_gap(corrected.poses, 0, 1)[-400:].mean() - 0.50) < 0.02


def _sensors() -> SensorModel:
    spec = SensorSpec(
        zeta=list(np.linspace(-math.pi / 2, math.pi / 2, 11)), sector_width=math.pi / 10, rays_per_sensor=5, range_m=0.8
    )
    return SensorModel(np.asarray(spec.zeta), spec.sector_width, spec.range_m, ray_offsets(spec))


def test_c2_obstacle_speed_is_a_cap() -> None:
    # a column follower at its gap (0.5 m) behind a leader driving at 0.1 m/s:
    # formation speed 0.1 m/s; an obstruction 0.6 m straight ahead
    sensors = _sensors()
    ir = np.full(11, 0.8)
    ir[5] = 0.6
    leader = LeaderState(x=0.7, y=0.0, phi=0.0, v=0.1, radius=0.1)
    obs = Observation(x=0.0, y=0.0, phi=0.0, v=0.0, radius=0.1, ir_m=ir, target=None, leader=leader)
    relation = Relation(robot=1, leader=0, kind="column", d=0.5)
    literal = decide(obs, relation, sensors, Params().paper_literal(), 0.0, 0.0)
    corrected = decide(obs, relation, sensors, Params(), 0.0, 0.0)
    assert literal.regime == corrected.regime == "obstacle"
    # eq. 16 as an attractor: toward the wall at 0.6 / 2 = 0.3 m/s
    assert math.isclose(literal.v_d, 0.6 / 2.0)
    assert math.isclose(literal.v_d, 0.3) and literal.v_d > 0.1  # faster than the formation
    assert math.isclose(corrected.v_d, 0.1)  # min(v_formation, d_min / T2c_obs)


def test_c3_line_along_track_feedback() -> None:
    literal = run_case("c3-line-lag", paper_literal=True)
    assert not literal.phase()["converged"]
    without = run_case("c3-line-lag", c3_line_along_track=False)
    assert not without.phase()["converged"]
    assert without.phase()["final_error_m"] > 0.5  # the lag never closes
    corrected = run_case("c3-line-lag")
    assert corrected.phase()["on_time"]


def test_c4_line_side() -> None:
    literal = run_case("c4-line-right", paper_literal=True)
    # C9 homes a follower that strays farther than D from its place: C4 off alone
    # still fails, and with C9 off too the follower flies off
    assert not run_case("c4-line-right", c4_line_side=False).phase()["converged"]
    without = run_case("c4-line-right", c4_line_side=False, c9_line_homing=False)
    for run in (literal, without):
        assert not run.phase()["converged"]
        assert run.phase()["final_error_m"] > 2.0  # the follower flies off
    corrected = run_case("c4-line-right")
    assert corrected.phase()["on_time"]
    assert corrected.phase()["final_error_m"] < 0.07


def _v_d_jumps(run: object, robot: int = 1, from_s: float = 10.0) -> int:
    diags = [d for d in run.diags if d.robot == robot and d.t_s >= from_s]  # type: ignore[attr-defined]
    v_d = np.array([d.v_d for d in diags])
    return int(np.sum(np.abs(np.diff(v_d)) > 0.2))


def test_c5_continuous_column_speed() -> None:
    literal = run_case("c5-oblique-pair", paper_literal=True)
    without = run_case("c5-oblique-pair", c5_continuous_column_speed=False)
    corrected = run_case("c5-oblique-pair")
    # 50 s of steady state: the literal branch flips v_d by 2 v_j many times
    assert _v_d_jumps(literal) >= 20
    assert _v_d_jumps(without) >= 20
    assert _v_d_jumps(corrected) == 0
    assert corrected.phase()["on_time"]


def test_c6_yielding() -> None:
    literal = run_case("c6-wedge", paper_literal=True)
    without = run_case("c6-wedge", c6_yielding=False)
    for run in (literal, without):
        assert not run.phase()["converged"], run.phase()
    corrected = run_case("c6-wedge")
    assert corrected.phase()["on_time"]
    assert corrected.summary["collisions"] == 0


def test_c7_give_way_lets_fig9_switch_to_column() -> None:
    without = run_case("fig9-diamond-column", c7_give_way=False)
    assert not without.summary["phases"][2]["converged"]
    corrected = run_case("fig9-diamond-column")
    assert corrected.summary["phases"][2]["on_time"]


@pytest.mark.parametrize("name", ["c8-diamond-tight", "c8-star-a-tight"])
def test_c8_teammate_places(name: str) -> None:
    # robot 3 passes between robots 1 and 2 to its place; their bodies hold it in the
    # obstacle regime at about v_j, short of its place, unless C8 clears them (or C13, which
    # takes eq. 16's d_min from what lies ahead only: it is off here too)
    literal = run_case(name, paper_literal=True)
    without = run_case(name, c8_teammate_places=False, c13_time_to_contact_ahead=False)
    for run in (literal, without):
        assert not run.phase()["on_time"], run.phase()
    assert without.phase()["final_error_m"] > 0.05  # robot 3 short of its place
    corrected = run_case(name)
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0


def test_c8_clears_a_teammate_beside_the_path_only() -> None:
    # robot 3 (column 0, gap 0.507) 0.14 m behind its place in a d = 0.3 diamond; robot 1
    # at its place ahead on the left: the 18 deg sensor's edge ray returns it at about 0.4 m
    sensors = _sensors()
    p = Params()
    leader = LeaderState(x=0.0, y=0.0, phi=0.0, v=0.2, radius=0.1)
    team = [
        (Relation(robot=0), 0.1),
        (Relation(robot=1, leader=0, kind="oblique", d=0.3, theta=math.pi / 4), 0.1),
        (Relation(robot=2, leader=0, kind="oblique", d=0.3, theta=-math.pi / 4), 0.1),
        (Relation(robot=3, leader=0, kind="column", d=0.507), 0.1),
    ]
    relation = team[3][0]
    mate = (-0.5 * math.cos(math.pi / 4), 0.5 * math.sin(math.pi / 4))
    x, phi = -0.707 - 0.14, 0.0
    ir = predicted_disc_readings(x, 0.0, phi, 0.1, sensors.offsets, *mate, 0.1)
    ir = np.minimum(ir, sensors.range_m)
    obs = Observation(x=x, y=0.0, phi=phi, v=0.2, radius=0.1, ir_m=ir, target=None, leader=leader)
    followers = followers_by_leader((r for r, _ in team), {r.robot: radius for r, radius in team})
    # C13 off too: it takes eq. 16's d_min from the returns ahead of the heading only
    off = p.with_overrides({"c8_teammate_places": False, "c13_time_to_contact_ahead": False})
    without = decide(obs, relation, sensors, off, 0.0, 0.0, followers)
    corrected = decide(obs, relation, sensors, p, 0.0, 0.0, followers)
    assert without.regime == "obstacle" and without.v_d < 0.21  # d_min / T_2c,obs: about v_j
    # formation speed v_j + 0.14 / T_2c (eq. 17 with C5): it closes on its place
    assert corrected.regime == "formation" and math.isclose(corrected.v_d, 0.27, abs_tol=0.01)
    # C8 alone keeps the force-lets; C15 drops that of a team-mate at its place (0.14 m off)
    c8_only = decide(obs, relation, sensors, p.with_overrides({"c15_formation_neighbours": False}), 0.0, 0.0, followers)
    assert c8_only.regime == "formation" and c8_only.f_obstacles == without.f_obstacles != 0.0
    assert corrected.f_obstacles == 0.0 and corrected.forcelets == ()
    # a team-mate whose place lies on the path (robot 1 in column at 0.75 m, between
    # robot 3 and its place) is kept: its return holds robot 3 in the obstacle regime
    on_path = [*team[:1], (Relation(robot=1, leader=0, kind="column", d=0.75), 0.1), *team[2:]]
    x = -1.3
    ir_on = np.minimum(predicted_disc_readings(x, 0.0, phi, 0.1, sensors.offsets, -0.95, 0.0, 0.1), sensors.range_m)
    blocked = decide(
        Observation(x=x, y=0.0, phi=phi, v=0.2, radius=0.1, ir_m=ir_on, target=None, leader=leader),
        relation,
        sensors,
        p,
        0.0,
        0.0,
        followers_by_leader((r for r, _ in on_path), {r.robot: radius for r, radius in on_path}),
    )
    assert blocked.regime == "obstacle"


def test_c9_line_homing() -> None:
    literal = run_case("c9-line-scattered", paper_literal=True)
    without = run_case("c9-line-scattered", c9_line_homing=False)
    for run in (literal, without):
        assert not run.phase()["converged"], run.phase()
    assert without.phase()["final_error_m"] > 2.0  # the tail of the line metres behind
    corrected = run_case("c9-line-scattered")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0


def test_paper_literal_fails_every_paper_scenario_somewhere() -> None:
    for name in ("fig9-diamond-column", "fig6-line", "fig12-hexagon"):
        literal = run_case(name, paper_literal=True)
        assert not literal.summary["converged"], name


def test_c10_safety_gap() -> None:
    # C12 (robot 2 homes on its relayed place) or C13 alone also keep this pair apart
    without = run_case(
        "c10-star-b-contact", c10_safety_gap=False, c12_relayed_places=False, c13_time_to_contact_ahead=False
    )
    assert without.summary["collisions"] > 0  # robot 2 touches its leader, robot 3
    assert without.summary["min_separation_m"] == 0.0
    corrected = run_case("c10-star-b-contact")
    assert corrected.summary["collisions"] == 0
    assert corrected.summary["min_separation_m"] > 0.05
    assert corrected.summary["converged"], corrected.summary["phases"]


def test_c11_pass_behind() -> None:
    # C12 (robot 4 homes on the place relayed from robot 3's place) also avoids this lock, as
    # does C23 (the line converges at 42.1 s with C11 and C12 off), and C22 slows the locked
    # pair (it does not converge either way, 1.3 m off with C22)
    without = run_case(
        "c11-line-lock",
        c11_pass_behind=False,
        c12_relayed_places=False,
        c22_brake_all_round=False,
        c23_line_lead=False,
    )
    assert not without.phase()["converged"], without.phase()
    assert without.phase()["final_error_m"] > 5.0  # robots 3 and 4 drive off locked side by side
    corrected = run_case("c11-line-lock")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0


def test_c11_heads_behind_a_leader_across_the_path() -> None:
    # a line follower (place on the leader's left, D = 0.7 m) 1.3 m to the leader's right:
    # the straight path to its place runs through the leader's body
    sensors = _sensors()
    leader = LeaderState(x=0.0, y=0.0, phi=0.0, v=0.2, radius=0.1)
    relation = Relation(robot=1, leader=0, kind="line", d=0.5, side=1)
    obs = Observation(
        x=0.0, y=-1.3, phi=math.pi / 2, v=0.2, radius=0.1, ir_m=np.full(11, 0.8), target=None, leader=leader
    )
    # C12 off: its goal, the place one tick on, would lie 0.01 m ahead of (0, 0.7)
    p = Params().with_overrides({"c12_relayed_places": False})
    without = decide(obs, relation, sensors, p.with_overrides({"c11_pass_behind": False}), 0.0, 0.0)
    corrected = decide(obs, relation, sensors, p, 0.0, 0.0)
    assert math.isclose(without.attractors[0][1], math.pi / 2)  # C9: straight at the place (0, 0.7)
    # C11: the point D behind the leader, (-0.7, 0)
    assert math.isclose(corrected.attractors[0][1], math.atan2(1.3, -0.7))
    # beside the path (follower well behind the leader), C9 acts unchanged
    behind = Observation(x=-1.5, y=-1.0, phi=0.0, v=0.2, radius=0.1, ir_m=np.full(11, 0.8), target=None, leader=leader)
    a = decide(behind, relation, sensors, Params(), 0.0, 0.0)
    b = decide(behind, relation, sensors, Params().with_overrides({"c11_pass_behind": False}), 0.0, 0.0)
    assert a.attractors == b.attractors


def test_c12_c13_column_scattered() -> None:
    # a column of 15 from scattered poses: every follower has to home on its place at once,
    # and robots crossing one another must not stop for a team-mate beside them
    corrected = run_case("c12-column-scattered")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0
    # C13 off with C17 and C19 too: the bunch stands in the obstacle regime and ends metres off;
    # C13 off alone, C17's feed-forward of the formation's speed drives the bunch on, and it converges
    no_c13 = {"c13_time_to_contact_ahead": False, "c17_formation_speed": False, "c19_leader_acceleration": False}
    for off in ({"c12_relayed_places": False}, no_c13):
        without = run_case("c12-column-scattered", **off)
        assert not without.phase()["converged"], (off, without.phase())
        assert without.phase()["final_error_m"] > 0.5, off  # robots metres off their places
    assert run_case("c12-column-scattered", c13_time_to_contact_ahead=False).phase()["on_time"]


def _column_follower(x: float, y: float, place: Place | None) -> tuple[Observation, Relation]:
    leader = LeaderState(x=0.0, y=0.0, phi=math.pi / 2, v=0.2, radius=0.1, place=place)
    obs = Observation(x=x, y=y, phi=0.0, v=0.2, radius=0.1, ir_m=np.full(11, 0.8), target=None, leader=leader)
    return obs, Relation(robot=2, leader=1, kind="column", d=0.5)


def test_c12_homes_on_the_place_relayed_from_the_leaders_place() -> None:
    sensors = _sensors()
    # the leader (at the origin, heading +y) is itself 3 m from its place (3, 0), heading +x
    # at 0.2 m/s: this follower's place lies D = 0.7 m behind that, at (2.3, 0)
    place = Place(x=3.0, y=0.0, phi=0.0, v=0.2)
    obs, relation = _column_follower(1.0, -2.0, place)
    corrected = decide(obs, relation, sensors, Params(), 0.0, 0.0)
    without = decide(obs, relation, sensors, Params().with_overrides({"c12_relayed_places": False}), 0.0, 0.0)
    assert math.isclose(without.attractors[0][1], math.atan2(2.0, -1.0))  # eq. 6: at the leader
    # C12: at (2.3, 0) one tick on at the place's speed, the place it relays in its next State
    x_place = 2.3 + 0.2 * Params().dt
    assert math.isclose(corrected.attractors[0][1], math.atan2(2.0, x_place - 1.0))
    assert corrected.place is not None and without.place is None
    assert math.isclose(corrected.place.x, x_place) and math.isclose(corrected.place.y, 0.0, abs_tol=1e-12)
    assert math.isclose(corrected.v_d, Params().v_max)  # v_place + e / T_2c, clamped
    # within D of its place behind the leader's pose (0, -0.7), the paper's dynamics act unchanged
    near, _ = _column_follower(0.1, -1.0, place)
    a = decide(near, relation, sensors, Params(), 0.0, 0.0)
    b = decide(near, relation, sensors, Params().with_overrides({"c12_relayed_places": False}), 0.0, 0.0)
    assert (a.attractors, a.v_d, a.omega) == (b.attractors, b.v_d, b.omega)


def test_c12_place_is_extrapolated_with_the_pose_under_compensation() -> None:
    from agents.step import AgentParams, leader_state
    from protocol.messages import State

    place = Place(x=1.0, y=2.0, phi=math.pi / 2, v=0.2)
    message = State(tick=10, t_s=0.5, robot=0, x=0.0, y=0.0, phi=0.0, v=0.1, place=place)
    for compensate, shift in ((False, 0.0), (True, 0.2 * 4 * 0.05)):
        p = AgentParams(1, {0: 0.1, 1: 0.1}, _sensors(), Params(compensate_latency=compensate), 0.05, 1, ())
        seen = leader_state(message, 4, p)  # four ticks old
        assert seen.place is not None
        assert math.isclose(seen.place.x, 1.0, abs_tol=1e-12) and math.isclose(seen.place.y, 2.0 + shift)
        assert math.isclose(seen.x, 0.1 * 4 * 0.05 if compensate else 0.0)


def _heading_sway(poses: np.ndarray, robot: int, last_s: float, dt: float = 0.05) -> float:
    """RMS of robot's heading off robot 0's over the last ``last_s`` seconds (rad)."""
    tail = poses[-round(last_s / dt) :, :, 2]
    off = (tail[:, robot] - tail[:, 0] + math.pi) % (2 * math.pi) - math.pi
    return float(np.sqrt(np.mean(off**2)))


def test_c14_lag_along_formation() -> None:
    # a formed line of seven: along its leader's own heading, each follower's lag carries the
    # leader's sway into its speed, and the sway grows down the chain to the tail, robot 6
    without = run_case("c14-line-sway", c14_lag_along_formation=False)
    assert not without.phase()["converged"], without.phase()
    corrected = run_case("c14-line-sway")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0
    sway_without, sway = _heading_sway(without.poses, 6, 50.0), _heading_sway(corrected.poses, 6, 50.0)
    assert sway_without > 1.5 * sway, (math.degrees(sway_without), math.degrees(sway))


def test_c14_takes_the_lag_along_the_places_heading() -> None:
    # a line follower at its place, D = 0.7 m left of its leader, the formation heading +x;
    # the leader's own heading swayed 15 deg to the left
    sensors = _sensors()
    sway = math.radians(15.0)
    place = Place(x=0.0, y=0.0, phi=0.0, v=0.2)
    leader = LeaderState(x=0.0, y=0.0, phi=sway, v=0.2, radius=0.1, place=place)
    relation = Relation(robot=1, leader=0, kind="line", d=0.5, side=1)
    obs = Observation(x=0.0, y=0.7, phi=0.0, v=0.2, radius=0.1, ir_m=np.full(11, 0.8), target=None, leader=leader)
    corrected = decide(obs, relation, sensors, Params(), 0.0, 0.0)
    without = decide(obs, relation, sensors, Params().with_overrides({"c14_lag_along_formation": False}), 0.0, 0.0)
    assert math.isclose(corrected.v_d, 0.2)  # abreast along +x: no lag
    # along the leader's heading the follower seems D sin(15 deg) ahead: C3 slows it down
    assert math.isclose(without.v_d, 0.2 - 0.7 * math.sin(sway) / Params().t2c_line)


def test_c15_c16_star_a_tight() -> None:
    # star-a at d = 0.357 m: robot 3 sits 0.122 m behind robot 0 and from robots 1 and 2
    corrected = run_case("c15-star-a-tight")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0
    d_b = (0.357 + 0.2) / math.sqrt(3) - 0.2
    assert abs(_gap(corrected.poses, 3, 0)[-600:].mean() - d_b) < 0.01
    # C15 off: robots 1 and 2 keep robot 3's force-let and stand off their places
    without = run_case("c15-star-a-tight", c15_formation_neighbours=False)
    assert not without.phase()["converged"], without.phase()
    errors = _errors(without)
    assert errors[1] > 0.1 and errors[2] > 0.1, errors
    # C16 off: robot 3 keeps the gap within which C10 masks nothing at 0.2 m/s, 0.05 + 0.2 / 2
    without = run_case("c15-star-a-tight", c16_closing_speed=False)
    assert not without.phase()["converged"], without.phase()
    assert _gap(without.poses, 3, 0)[-600:].mean() > 0.14
    assert _errors(without)[3] > 0.1


def _relative_errors(run: CaseRun) -> np.ndarray:
    """Each follower's e_i / D_i, tick by tick, over the last phase's relations (robot 0's NaN)."""
    relations = run.scenario.phases[-1].relations
    radii = np.array([r.radius for r in run.scenario.robots])
    dt = run.scenario.dt
    errors, scale = follower_errors(run.poses, reference_headings(run.poses[:, :, 2], dt), relations, radii)
    relative: np.ndarray = errors / scale
    return relative


def _errors(run: CaseRun, last_s: float = 30.0) -> np.ndarray:
    """Each follower's mean e_i / D_i over the last ``last_s`` seconds (NaN for robot 0)."""
    return _relative_errors(run)[-round(last_s / run.scenario.dt) :].mean(axis=0)


def test_c15_places_the_leaders_co_followers() -> None:
    # star-a, d = 0.5 m: robot 4, a column behind robot 3, places robots 1 and 2 from robot
    # 3's relayed place; robot 3's place (-D_3, 0) with the formation heading +x
    relations = make_star_a(5, 0.5, 0.1)
    followers = followers_by_leader(relations, dict.fromkeys(range(5), 0.1))
    d_a, d_b = star_gaps(0.5, 0.1)
    place = Place(x=-(d_b + 0.2), y=0.0, phi=0.0, v=0.2)
    leader = LeaderState(x=place.x, y=place.y, phi=0.3, v=0.2, radius=0.1, place=place)
    places = co_follower_places(leader, 3, followers)
    centre = d_a + 0.2
    expected = [(-centre * math.cos(math.pi / 6), side * centre * math.sin(math.pi / 6)) for side in (1, -1)]
    assert len(places) == 2
    for (x, y, radius), (ex, ey) in zip(places, expected, strict=True):
        assert math.isclose(x, ex) and math.isclose(y, ey) and radius == 0.1
    # robot 3 (a follower of the team leader) has no co-followers to place
    assert co_follower_places(leader, 0, followers) == []


def test_c16_masks_a_leader_closing_at_no_speed() -> None:
    # a column follower 0.12 m behind its leader, both at 0.2 m/s: C10's gap at v = 0.2 is
    # 0.15 m, at the closing speed 0 it is g_safe
    sensors = _sensors()
    leader = LeaderState(x=0.32, y=0.0, phi=0.0, v=0.2, radius=0.1)
    ir = np.minimum(predicted_disc_readings(0.0, 0.0, 0.0, 0.1, sensors.offsets, 0.32, 0.0, 0.1), sensors.range_m)
    obs = Observation(x=0.0, y=0.0, phi=0.0, v=0.2, radius=0.1, ir_m=ir, target=None, leader=leader)
    relation = Relation(robot=1, leader=0, kind="column", d=0.12)
    corrected = decide(obs, relation, sensors, Params(), 0.0, 0.0)
    without = decide(obs, relation, sensors, Params().with_overrides({"c16_closing_speed": False}), 0.0, 0.0)
    assert corrected.regime == "formation" and corrected.masked > 0
    assert without.regime == "obstacle" and without.masked == 0


def _errors_between(run: CaseRun, from_s: float, until_s: float) -> np.ndarray:
    """Each follower's mean e_i / D_i from ``from_s`` to ``until_s`` (NaN for robot 0)."""
    dt = run.scenario.dt
    return _relative_errors(run)[round(from_s / dt) : round(until_s / dt)].mean(axis=0)


def test_c17_column_start_under_link_faults() -> None:
    # star-a of 13 from rest, latency 5 ticks and 30 % drop: robots 3-12 are a column
    corrected = run_case("c17-star-a-start")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0
    with_c17 = _errors_between(corrected, 5.0, 15.0)
    assert with_c17[12] < 0.1, with_c17
    # C17 off (C19 too, which also passes a start on at once): the team leader's start reaches
    # the tail link by link, the lag grows down the column
    without = run_case("c17-star-a-start", c17_formation_speed=False, c19_leader_acceleration=False)
    assert not without.phase()["converged"], without.phase()
    lag = _errors_between(without, 5.0, 15.0)
    assert lag[12] > 0.1 and lag[12] > 1.5 * with_c17[12], (lag, with_c17)
    assert list(lag[6:13]) == sorted(lag[6:13]), lag


def test_c17_feeds_the_faster_of_the_leader_and_its_place() -> None:
    place = Place(x=0.0, y=0.0, phi=0.0, v=0.2)
    standing = LeaderState(x=0.0, y=0.0, phi=0.0, v=0.0, radius=0.1, place=place)
    catching_up = LeaderState(x=-0.3, y=0.0, phi=0.0, v=0.28, radius=0.1, place=place)
    d = 0.5
    assert formation_speed(standing, place, d, d, True) == 0.2  # a leader's start or slowing is not passed on
    assert formation_speed(catching_up, place, d, d, True) == 0.28  # nor is a leader left behind
    assert formation_speed(standing, place, d - 0.01, d, True) == 0.0  # nearer than its gap: v_j
    assert formation_speed(standing, place, d, d, False) == 0.0  # eq. 17 as written: v_j
    assert formation_speed(standing, None, d, d, True) == 0.0  # no relayed place (C12 off): v_j


def _stop_and_path(run: CaseRun) -> tuple[int, float]:
    """The tick the team leader stops for good, and the direction of its last 2 m of path."""
    poses = run.poses[:, 0]
    moving = np.nonzero(np.hypot(*np.diff(poses[:, :2], axis=0).T) > 1e-9)[0]
    stop = int(moving[-1]) + 1
    back = next(k for k in range(stop, -1, -1) if math.dist(poses[stop, :2], poses[k, :2]) > 2.0)
    dx, dy = poses[stop, :2] - poses[back, :2]
    return stop, math.atan2(dy, dx)


def test_c18_column_stops_facing_the_way_it_travelled() -> None:
    # a column of 6 at d = 0.8 m drives 12 m to its target and stands there: its tail is
    # 5 m behind the team leader, whose heading at the stop sets every place
    corrected = run_case("c18-column-arrival")
    assert corrected.phase()["on_time"], corrected.phase()
    stop, path = _stop_and_path(corrected)
    assert stop * corrected.scenario.dt < 75.0  # it stands for the last 5 s at least
    assert abs(math.degrees(corrected.poses[-1, 0, 2] - path)) < 1.0
    # C18 off: it holds the heading the noise gave it at the stop, 10 deg off its path, and
    # the tail, at rest, is out of its place
    without = run_case("c18-column-arrival", c18_travel_heading=False)
    assert not without.phase()["converged"], without.phase()
    _, path_without = _stop_and_path(without)
    assert abs(math.degrees(without.poses[-1, 0, 2] - path_without)) > 5.0
    assert without.phase()["final_error_m"] > 2 * corrected.phase()["final_error_m"]


def test_c18_travel_heading_is_a_low_pass_over_the_path() -> None:
    length = 0.6
    assert travel_heading(None, 0.3, 0.2, 0.05, length) == 0.3  # the first tick: its heading
    assert travel_heading(0.1, 0.3, 0.0, 0.05, length) == 0.1  # standing: held
    alpha = 1.0 - math.exp(-0.2 * 0.05 / length)
    assert math.isclose(travel_heading(0.1, 0.3, 0.2, 0.05, length), 0.1 + alpha * 0.2)
    # twice the speed, twice the path: the same as two ticks at the speed
    once = travel_heading(travel_heading(0.1, 0.3, 0.2, 0.05, length), 0.3, 0.2, 0.05, length)
    assert math.isclose(travel_heading(0.1, 0.3, 0.4, 0.05, length), once)
    # across +-pi the low-pass takes the short way round
    assert abs(travel_heading(3.1, -3.1, 0.2, 0.05, length)) > 3.1


def test_c18_travel_heading_is_the_team_leaders_only() -> None:
    team = {0: Relation(robot=0), 1: Relation(robot=1, leader=0, kind="column", d=0.5)}
    p = AgentParams(1, {0: 0.1, 1: 0.1}, _sensors(), Params(), 0.05, 1, ())
    state = follow(AgentState(team=team, followers=followers_by_leader(team.values(), p.radii)), 0, p)
    ir = [0.8] * 11

    def step(state: AgentState, tick: int) -> AgentState:
        sense = Sense(tick=tick, t_s=tick * 0.05, robot=1, x=0.0, y=0.0, phi=0.4, ir_m=ir, target=(9.0, 0.0))
        return agent_step(state, StepInputs(sense), p, np.random.default_rng(tick))[0]

    state, lost = receive_liveliness(state, 0, False, p)  # robot 0 gone: robot 1 leads the team
    assert lost
    state = step(state, 0)
    assert state.phibar == 0.4
    state, _ = receive_liveliness(state, 0, True, p)  # back, and heard: robot 1 follows again
    state.links[0].arrive(State(tick=1, t_s=0.05, robot=0, x=0.6, y=0.0, phi=0.0, v=0.0))
    state = step(state, 1)
    assert state.phibar is None  # a later lead starts from its own heading, not this one


def test_c19_column_stands_at_its_gaps_when_the_team_stops() -> None:
    # a column of 8 at d = 0.5 m under link faults drives 12 m and stands: without C19 each
    # follower runs into its gap as the team stops, and standing it cannot back out
    corrected = run_case("c19-column-settle")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0
    last = corrected.poses[-1]
    gaps = np.hypot(*(last[1:, :2] - last[:-1, :2]).T) - 0.2
    assert np.all(np.abs(gaps - 0.5) < 0.01), gaps
    without = run_case("c19-column-settle", c19_leader_acceleration=False)
    assert not without.phase()["converged"], without.phase()
    last = without.poses[-1]
    gaps_without = np.hypot(*(last[1:, :2] - last[:-1, :2]).T) - 0.2
    assert gaps_without.min() < 0.5 - 0.08, gaps_without  # the tail stands 0.1 m into its gap
    assert np.all(gaps_without < gaps), (gaps_without, gaps)


def test_c19_leader_acceleration_from_its_last_two_states() -> None:
    team = {0: Relation(robot=0), 1: Relation(robot=1, leader=0, kind="column", d=0.5)}
    state = AgentState(team=team, followers=followers_by_leader(team.values(), {0: 0.1, 1: 0.1}))

    def told(tick: int, v: float, robot: int = 0) -> State:
        return State(tick=tick, t_s=tick * 0.05, robot=robot, x=0.0, y=0.0, phi=0.0, v=v)

    state, a_j = leader_acceleration(state, told(10, 0.2), 0.05)
    assert a_j == 0.0  # the first State: not known
    state, a_j = leader_acceleration(state, told(13, 0.17), 0.05)  # two dropped between
    assert a_j == pytest.approx(-0.03 / (3 * 0.05))
    assert leader_acceleration(state, told(13, 0.17), 0.05)[1] == a_j  # the same State again
    assert leader_acceleration(state, told(12, 0.18), 0.05) == (state, a_j)  # an older one, reordered
    assert leader_acceleration(state, told(30, 0.1), 0.05)[1] == 0.0  # across a gap of 17 ticks
    assert leader_acceleration(state, told(14, 0.1, robot=2), 0.05)[1] == 0.0  # another leader
    # eqs. 17-18 lead by a_j / c_v, and not at all with C19 off
    j = LeaderState(x=1.0, y=0.0, phi=0.0, v=0.17, radius=0.1, a=-0.2)
    assert lead_speed(j, Params()) == pytest.approx(-0.2 / Params().c_v)
    assert lead_speed(j, Params(c19_leader_acceleration=False)) == 0.0


def test_c20_robots_closing_head_on_stop_short() -> None:
    # atlas turn case 76's start: robots 7 and 14 close head-on at 0.26 m/s each, both in
    # the obstacle regime; eq. 15 alone slows them too late and they touch at 8.0 s
    corrected = run_case("c20-square-start")
    assert corrected.summary["collisions"] == 0
    assert corrected.summary["min_separation_m"] > 0.01
    # C22 (the same cap along the ray to every return) also stops them short
    without = run_case("c20-square-start", c20_brake=False, c22_brake_all_round=False)
    assert without.summary["collisions"] > 0


def test_c20_brakes_at_once_in_the_obstacle_regime() -> None:
    # an obstruction 0.1 m dead ahead at 0.26 m/s: C20 cuts the speed at once to
    # c_v (0.1 - g_stop); eq. 15 alone takes it down by dt c_v (v - v_d) a tick
    ir = np.full(11, 0.8)
    ir[5] = 0.1
    obs = Observation(x=0.0, y=0.0, phi=0.0, v=0.26, radius=0.1, ir_m=ir, target=(9.0, 0.0), leader=None)
    p = Params()
    braked = decide(obs, Relation(robot=0), _sensors(), p, 0.0, 0.0)
    assert braked.regime == "obstacle"
    assert braked.v_next == pytest.approx(p.c_v * (0.1 - p.stop_gap))
    lagged = decide(obs, Relation(robot=0), _sensors(), Params(c20_brake=False, c22_brake_all_round=False), 0.0, 0.0)
    assert lagged.v_next == pytest.approx(0.26 + p.dt * p.c_v * (lagged.v_d - 0.26))
    assert lagged.v_next > braked.v_next + 0.05
    # a team-mate beside it (zeta = -90 deg) nearer than the obstruction ahead: the cap is from
    # what lies ahead (eq. 16's d_min), so a robot passing beside another is not held back
    ir_beside = np.full(11, 0.8)
    ir_beside[0], ir_beside[5] = 0.03, 0.3
    beside = Observation(x=0.0, y=0.0, phi=0.0, v=0.26, radius=0.1, ir_m=ir_beside, target=(9.0, 0.0), leader=None)
    passing = decide(beside, Relation(robot=0), _sensors(), p, 0.0, 0.0)
    assert passing.regime == "obstacle"
    assert passing.v_next == pytest.approx(min(p.c_v * (0.3 - p.stop_gap), 0.26 + p.dt * p.c_v * (passing.v_d - 0.26)))
    assert passing.v_next > 0.2
    # nothing in the way: C20 does not act
    clear = Observation(
        x=0.0, y=0.0, phi=0.0, v=0.26, radius=0.1, ir_m=np.full(11, 0.8), target=(9.0, 0.0), leader=None
    )
    assert decide(clear, Relation(robot=0), _sensors(), p, 0.0, 0.0).v_next > 0.2


def _off_square(run: CaseRun) -> np.ndarray:
    """How far (deg) each follower of a line (robot i on robot i - 1's left) stands turned off
    eq. 3's psi_d at the run's end, the bearing of its leader plus 90 deg (NaN for robot 0)."""
    last = run.poses[-1]
    off = np.full(len(last), np.nan)
    dx, dy = (last[:-1, :2] - last[1:, :2]).T
    off[1:] = np.degrees(np.abs((last[1:, 2] - np.arctan2(dy, dx) - math.pi / 2 + math.pi) % (2 * math.pi) - math.pi))
    return off


def test_c21_line_stands_square_to_its_leaders_when_the_team_stops() -> None:
    # a line of 8 at d = 0.5 m drives 12 m and stands: without C21 each follower stands turned
    # by eq. 2's approach and divert attractors (their weights answer a gap error of mm) and by
    # heading noise, and its own follower's place is laid out turned with it
    corrected = run_case("c21-line-stand")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.summary["collisions"] == 0
    assert np.all(_off_square(corrected)[1:] < 0.5), _off_square(corrected)
    # C23 (the line's lead as the formation slows) also carries it: 0.057 m off with C21 off
    without = run_case("c21-line-stand", c21_stand_beside=False, c23_line_lead=False)
    assert not without.phase()["converged"], without.phase()
    assert np.max(_off_square(without)[1:]) > 3.0, _off_square(without)


def _line_follower(v: float) -> tuple[Observation, Relation]:
    # robot 1 stands 0.05 m ahead of its place D = 0.7 m on its leader's left, both heading +x
    # at v, and so does the leader's place (its pose, C12)
    leader = LeaderState(x=0.0, y=0.0, phi=0.0, v=v, radius=0.1, place=Place(x=0.0, y=0.0, phi=0.0, v=v))
    obs = Observation(x=0.05, y=0.7, phi=0.0, v=v, radius=0.1, ir_m=np.full(11, 0.8), target=None, leader=leader)
    return obs, Relation(robot=1, leader=0, kind="line", d=0.5, side=1)


def test_c21_faces_square_to_its_leader_while_the_formation_stands() -> None:
    obs, relation = _line_follower(0.0)
    p = Params()
    psi_d = math.atan2(-0.7, -0.05) + math.pi / 2  # eq. 3: the bearing of the leader plus 90 deg
    drive = standing_drive(obs, psi_d, 0.0, p.k_line)
    assert drive.holds_heading and drive.attractors == ((p.k_line, psi_d),)
    assert drive.rate == pytest.approx(p.k_line * math.sin(psi_d))  # turns right, to -4.1 deg
    standing = decide(obs, relation, _sensors(), p, 1.0, 0.0)
    ((gain, direction),) = standing.attractors
    assert gain == p.k_line and direction == pytest.approx(psi_d)
    assert standing.omega == pytest.approx(p.k_line * math.sin(psi_d))  # no heading noise
    # a formation that moves, or C21 off: eq. 2's approach and divert attractors, and noise
    moving, _ = _line_follower(0.2)
    for mover, params in ((moving, p), (obs, p.with_overrides({"c21_stand_beside": False}))):
        decision = decide(mover, relation, _sensors(), params, 1.0, 0.0)
        assert len(decision.attractors) == 2
        assert decision.omega != pytest.approx(decision.phi_dot)


def test_c22_robot_beside_another_stays_off_it() -> None:
    # atlas obstacles case 98's start under link faults: robot 1 stands wedged beside robot 7;
    # nothing lies ahead (eq. 16 and C20 see no obstruction) and it drives on into 7's side
    without = run_case("c22-square-obstacles", c22_brake_all_round=False)
    assert without.summary["collisions"] >= 1, without.summary["collisions"]
    corrected = run_case("c22-square-obstacles")
    assert corrected.summary["collisions"] == 0
    assert corrected.summary["min_separation_m"] > 0.0


def test_c22_caps_the_speed_toward_every_return() -> None:
    # a return 0.03 m off at zeta = -72 deg (sensor 1), none ahead: not the obstacle regime,
    # so C20 does not act; C22 caps v cos(zeta) at c_v (0.03 - g_stop)
    ir = np.full(11, 0.8)
    ir[1] = 0.03
    obs = Observation(x=0.0, y=0.0, phi=0.0, v=0.26, radius=0.1, ir_m=ir, target=(9.0, 0.0), leader=None)
    sensors, p = _sensors(), Params()
    capped = decide(obs, Relation(robot=0), sensors, p, 0.0, 0.0)
    assert capped.regime == "leader"
    assert capped.v_next == pytest.approx(p.c_v * (0.03 - p.stop_gap) / math.cos(sensors.zeta_s[1]))
    free = decide(obs, Relation(robot=0), sensors, p.with_overrides({"c22_brake_all_round": False}), 0.0, 0.0)
    assert free.v_next == pytest.approx(0.26 + p.dt * p.c_v * (free.v_d - 0.26))
    assert free.v_next > capped.v_next + 0.1
    # square beside it (zeta = -90 deg) the robot does not close on the return: no cap
    ir_beside = np.full(11, 0.8)
    ir_beside[0] = 0.03
    beside = Observation(x=0.0, y=0.0, phi=0.0, v=0.26, radius=0.1, ir_m=ir_beside, target=(9.0, 0.0), leader=None)
    assert decide(beside, Relation(robot=0), sensors, p, 0.0, 0.0).v_next == pytest.approx(free.v_next)


def test_c23_line_holds_its_places_from_a_standing_start() -> None:
    # a line of 11 at d = 0.512 m starts in formation at rest: without C23 the start reaches
    # each follower half a second after its leader and the line's far half falls behind
    corrected = run_case("c23-line-start")
    assert corrected.phase()["on_time"], corrected.phase()
    assert corrected.phase()["settling_s"] < 1.0, corrected.phase()
    assert corrected.summary["collisions"] == 0
    assert np.nanmax(_relative_errors(corrected)) < 0.1
    without = run_case("c23-line-start", c23_line_lead=False)
    assert not without.phase()["converged"], without.phase()
    errors = _relative_errors(without)
    assert np.nanmax(errors) > 0.15, np.nanmax(errors)
    tick, robot = np.unravel_index(np.nanargmax(errors), errors.shape)
    assert robot >= 6, robot  # in the line's far half


def test_c23_line_speed_leads_by_the_formations_acceleration() -> None:
    obs, relation = _line_follower(0.2)
    assert obs.leader is not None
    # the leader itself speeds up at 0.5 m/s^2 as it sways; the formation at 0.1
    accelerating = replace(obs, leader=replace(obs.leader, a=0.5, a_place=0.1))
    p = Params()
    steady = decide(obs, relation, _sensors(), p, 0.0, 0.0).v_d
    lead = decide(accelerating, relation, _sensors(), p, 0.0, 0.0).v_d - steady
    assert lead == pytest.approx(0.1 / p.c_v)
    assert accelerating.leader is not None
    assert line_lead_speed(accelerating.leader, p) == pytest.approx(0.1 / p.c_v)
    without = p.with_overrides({"c23_line_lead": False})
    assert line_lead_speed(accelerating.leader, without) == 0.0
    assert decide(accelerating, relation, _sensors(), without, 0.0, 0.0).v_d == pytest.approx(
        decide(obs, relation, _sensors(), without, 0.0, 0.0).v_d
    )


def test_c23_formation_acceleration_from_the_places_relayed() -> None:
    team = {0: Relation(robot=0), 1: Relation(robot=1, leader=0, kind="line", d=0.5, side=1)}
    state = AgentState(team=team, followers=followers_by_leader(team.values(), {0: 0.1, 1: 0.1}))

    def told(tick: int, v: float, v_place: float | None) -> State:
        place = None if v_place is None else Place(x=0.0, y=0.0, phi=0.0, v=v_place)
        return State(tick=tick, t_s=tick * 0.05, robot=0, x=0.0, y=0.0, phi=0.0, v=v, place=place)

    state, a_place = place_acceleration(state, told(10, 0.2, 0.1), 0.05)
    assert a_place == 0.0  # the first State: not known
    state, a_place = place_acceleration(state, told(12, 0.3, 0.12), 0.05)
    assert a_place == pytest.approx(0.02 / (2 * 0.05))  # the place's speed, not the leader's
    assert place_acceleration(state, told(11, 0.0, 0.0), 0.05) == (state, a_place)  # older: reordered
    # the team leader relays no place: its own speed is the formation's
    fresh = AgentState(team=team, followers=state.followers)
    fresh, _ = place_acceleration(fresh, told(10, 0.2, None), 0.05)
    assert place_acceleration(fresh, told(11, 0.21, None), 0.05)[1] == pytest.approx(0.01 / 0.05)
