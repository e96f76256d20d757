"""One decision of one robot: heading (eq. 14) and path velocity (eq. 15) for a tick.

Pure: the observation, the relation, the parameters and this tick's noise
samples go in; the turn rate and the next path velocity come out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from types import MappingProxyType
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from agents import dynamics as dyn
from agents.formations import desired_position
from agents.params import Params
from agents.sensing import SensorModel, explained, in_view, predicted_hits
from protocol.messages import Place, Relation

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LeaderState:
    """What a follower knows of its leader: pose, path velocity, body radius and (C12) the
    leader's own place in formation (None: its pose)."""

    x: float
    y: float
    phi: float
    v: float
    radius: float
    place: Place | None = None
    a: float = 0.0
    """C19: the leader's path acceleration, from its last two States (0: not known)."""
    a_place: float = 0.0
    """C23: the acceleration of the place relayed with them (the formation's; 0: not known)."""


@dataclass(frozen=True)
class Observation:
    """What the robot senses this tick (its ``sense`` message and its leader's ``state``)."""

    x: float
    y: float
    phi: float
    v: float
    radius: float
    ir_m: FloatArray | Sequence[float]
    target: tuple[float, float] | None
    leader: LeaderState | None
    phibar: float | None = None
    """C18, the team leader: its travel heading (``step.travel_heading``)."""


@dataclass(frozen=True)
class Decision:
    omega: float
    v_next: float
    phi_dot: float
    f_obstacles: float
    f_formation: float
    v_d: float
    regime: Literal["leader", "formation", "obstacle"]
    masked: int
    attractors: tuple[tuple[float, float], ...] = ()
    """(strength, direction) of each -strength * sin(phi - direction) term of the formation field."""
    forcelets: tuple[tuple[float, float, float], ...] = ()
    """(psi_s, lambda_s, sigma_s) of each force-let (eq. 11) acting this tick."""
    place: Place | None = None
    """C12: this robot's place in formation one tick on, for its next State (None: its pose)."""


@dataclass(frozen=True)
class FormationDrive:
    """The formation (or target) contribution: phi-dot, its attractor direction, v_formation.

    ``attractors`` lists the field's terms as (strength, direction), each
    contributing -strength * sin(phi - direction): what diagnostics sample over phi.
    """

    rate: float
    direction: float
    speed: float
    attractors: tuple[tuple[float, float], ...] = ()
    holds_heading: bool = False
    """The team leader at its target, or a line follower at its place while the formation
    stands (C21): no heading noise, so that its heading (and with it the formation's desired
    places) stays put while it stands still, or turns to the heading it travelled with (C18)
    or square to its leader (C21); force-lets still turn it."""


def target_drive(obs: Observation, p: Params) -> FormationDrive:
    """Team leader: target attractor and min(v_cruise, d_tar/T_2c,tar); on arrival it stops
    and holds its heading (docs/measures.md), with C18 the heading it travelled with."""
    if obs.target is None:
        return FormationDrive(0.0, obs.phi, 0.0, holds_heading=True)
    d_tar = math.hypot(obs.target[0] - obs.x, obs.target[1] - obs.y)
    if d_tar < p.arrive_radius:
        if p.c18_travel_heading and obs.phibar is not None:  # C18: turn, standing, to phibar
            rate = dyn.target_rate(obs.phi, obs.phibar, p.lambda_tar)
            return FormationDrive(rate, obs.phibar, 0.0, ((p.lambda_tar, obs.phibar),), holds_heading=True)
        return FormationDrive(0.0, obs.phi, 0.0, holds_heading=True)
    psi_tar = dyn.bearing(obs.x, obs.y, *obs.target)
    return FormationDrive(
        dyn.target_rate(obs.phi, psi_tar, p.lambda_tar),
        psi_tar,
        dyn.target_speed(d_tar, p.v_cruise, p.t2c_tar),
        ((p.lambda_tar, psi_tar),),
    )


def relayed_place(relation: Relation, j: LeaderState, radius: float, dt: float) -> Place:
    """C12: this follower's place p_i* laid out from its leader's place (its pose when the
    leader sends none: the team leader), with the place's heading and speed, advanced one
    tick dt (it goes out with the next State)."""
    leader_place = j.place or Place(x=j.x, y=j.y, phi=j.phi, v=j.v)
    x, y = desired_position(relation, leader_place.x, leader_place.y, leader_place.phi, radius, j.radius)
    step = leader_place.v * dt
    return Place(
        x=x + step * math.cos(leader_place.phi),
        y=y + step * math.sin(leader_place.phi),
        phi=leader_place.phi,
        v=leader_place.v,
    )


def homing_speed_to(obs: Observation, goal: Place, p: Params) -> float:
    """C12: eq. 17's gap-keeping speed with the relayed place, e metres away, in the leader's
    stead, clamped to [v_min, v_max]."""
    e = math.hypot(goal.x - obs.x, goal.y - obs.y)
    return dyn.clamp(dyn.homing_speed(goal.v, e, p.t2c), p.v_min, p.v_max)


def homing_drive(obs: Observation, goal: Place, gain: float, p: Params) -> FormationDrive:
    """C12: head straight for the relayed place (-k sin(phi - psi_place), eq. 6's form) at
    ``homing_speed_to``."""
    direction = dyn.bearing(obs.x, obs.y, goal.x, goal.y)
    return FormationDrive(
        dyn.column_rate(obs.phi, direction, gain), direction, homing_speed_to(obs, goal, p), ((gain, direction),)
    )


def homing(obs: Observation, relation: Relation, j: LeaderState) -> bool:
    """Farther than D = d + R_i + R_j from the place p_i* laid out from the leader's pose:
    the homing regime of C9 (lines) and C12."""
    px, py = desired_position(relation, j.x, j.y, j.phi, obs.radius, j.radius)
    return math.hypot(px - obs.x, py - obs.y) > relation.d + obs.radius + j.radius


def formation_speed(j: LeaderState, goal: Place | None, gap: float, desired_gap: float, c17: bool) -> float:
    """The speed eq. 17 feeds forward: v_j, or with C17, while the follower is no nearer
    its (virtual) leader than its gap, the faster of v_j and the relayed place's speed
    v_place (C12), so that a start or a slowing is not passed down a column link by link."""
    if c17 and goal is not None and gap >= desired_gap:
        return max(j.v, goal.v)
    return j.v


def lead_speed(j: LeaderState, p: Params) -> float:
    """C19: a_j / c_v, the speed by which eq. 15's lag (1 / c_v) trails a leader that
    accelerates at a_j; added to eq. 17's v_d, the follower's speed keeps with v_j."""
    return j.a / p.c_v if p.c19_leader_acceleration else 0.0


def line_lead_speed(j: LeaderState, p: Params) -> float:
    """C23: a_place / c_v, C19's lead for a line follower from the formation's acceleration
    (its relayed place's, C12) rather than its leader's own, whose swaying speed it would
    pass on undamped down the line; added to eq. 18's v_d."""
    return j.a_place / p.c_v if p.c23_line_lead else 0.0


def standing_drive(obs: Observation, psi_d: float, speed: float, gain: float) -> FormationDrive:
    """C21: a line follower standing at its place while the formation stands turns to eq. 3's
    psi_d, square to the bearing of its leader (-k sin(phi - psi_d), eq. 6's form), without
    heading noise, as the team leader does at its target (C18); its speed stays eq. 18's."""
    return FormationDrive(dyn.column_rate(obs.phi, psi_d, gain), psi_d, speed, ((gain, psi_d),), holds_heading=True)


def follower_drive(
    obs: Observation, relation: Relation, j: LeaderState, p: Params, goal: Place | None = None
) -> FormationDrive:
    """Line (eqs. 1-5, 18), column (eqs. 6, 17) or oblique (eqs. 7-9, 17) toward leader j.

    ``goal``: the place relayed down the chain (C12), homed on while far from the place.
    """
    if relation.kind == "line":
        psi_ij = dyn.bearing(obs.x, obs.y, j.x, j.y)
        d_ij = dyn.gap(obs.x, obs.y, j.x, j.y, obs.radius, j.radius)
        rate = dyn.line_rate(
            obs.phi, psi_ij, d_ij, relation.d, relation.side, p.k_line, p.delta_psi, p.mu, p.c4_line_side
        )
        psi_d = dyn.line_desired_direction(psi_ij, relation.side)
        psi_approach, psi_divert = dyn.line_attractor_directions(psi_d, p.delta_psi, relation.side, p.c4_line_side)
        k_app = dyn.approach_strength(d_ij, relation.d, p.mu)
        k_div = dyn.divert_strength(d_ij, relation.d, p.mu)
        direction = dyn.line_resultant_attractor(
            psi_ij, d_ij, relation.d, relation.side, p.delta_psi, p.mu, p.c4_line_side
        )
        # C14: along the formation's heading (the relayed place's, C12), not the leader's own
        track = goal.phi if p.c14_lag_along_formation and goal is not None else j.phi
        lag = dyn.along_track_lag(obs.x, obs.y, j.x, j.y, track)
        speed = dyn.line_speed(j.v, lag, p.t2c_line, p.c3_line_along_track) + line_lead_speed(j, p)
        far = homing(obs, relation, j)
        attractors: tuple[tuple[float, float], ...] = ((p.k_line * k_app, psi_approach), (p.k_line * k_div, psi_divert))
        if p.c21_stand_beside and goal is not None and max(goal.v, speed) < p.stand_speed and not far:
            return standing_drive(obs, psi_d, dyn.clamp(speed, p.v_min, p.v_max), p.k_line)
        if p.c9_line_homing and far:
            centre = relation.d + obs.radius + j.radius
            if goal is not None:  # C12: the place relayed down the chain
                px, py = goal.x, goal.y
                speed = homing_speed_to(obs, goal, p)
            else:
                px, py = desired_position(relation, j.x, j.y, j.phi, obs.radius, j.radius)
            direction = dyn.bearing(obs.x, obs.y, px, py)
            if p.c11_pass_behind and dyn.segment_distance(j.x, j.y, obs.x, obs.y, px, py) < obs.radius + j.radius:
                direction = dyn.bearing(obs.x, obs.y, *dyn.behind_point(j.x, j.y, j.phi, centre))
            rate = dyn.column_rate(obs.phi, direction, p.k_line)
            attractors = ((p.k_line, direction),)
    else:
        if relation.kind == "oblique":
            tx, ty = dyn.virtual_leader_position(j.x, j.y, j.phi, relation.d, relation.theta, obs.radius, j.radius)
            d_desired = dyn.virtual_gap(relation.d, relation.theta, obs.radius, j.radius)
            gain = p.k_oblique
        else:
            tx, ty, d_desired, gain = j.x, j.y, relation.d, p.k_col
        if p.c7_give_way:
            lead = dyn.along_track_lag(obs.x, obs.y, tx, ty, j.phi)
            if lead < p.give_way_fraction * (d_desired + obs.radius + j.radius):
                return FormationDrive(dyn.column_rate(obs.phi, j.phi, gain), j.phi, 0.0, ((gain, j.phi),))
        if goal is not None and homing(obs, relation, j):
            return homing_drive(obs, goal, gain, p)
        if relation.kind == "oblique":
            direction = dyn.virtual_leader_direction(
                obs.x, obs.y, j.x, j.y, j.phi, relation.d, relation.theta, obs.radius, j.radius
            )
            rate = dyn.oblique_rate(obs.phi, direction, gain)
        else:
            direction = dyn.bearing(obs.x, obs.y, tx, ty)
            rate = dyn.column_rate(obs.phi, direction, gain)
        d_i = dyn.gap(obs.x, obs.y, tx, ty, obs.radius, j.radius)
        feed = formation_speed(j, goal, d_i, d_desired, p.c17_formation_speed)
        speed = dyn.column_speed(feed, d_i, d_desired, p.t2c, p.c5_continuous_column_speed) + lead_speed(j, p)
        attractors = ((gain, direction),)
    return FormationDrive(rate, direction, dyn.clamp(speed, p.v_min, p.v_max), attractors)


def leader_mask(obs: Observation, sensors: SensorModel, p: Params, sensed: Sequence[int]) -> set[int]:
    """Correction C1: the sensors of ``sensed`` whose return the leader's body explains."""
    j = obs.leader
    if j is None:
        return set()
    predicted = predicted_hits(obs.x, obs.y, obs.phi, obs.radius, sensors, sensed, j.x, j.y, j.radius)
    return explained(obs.ir_m, sensed, predicted, p.mask_tolerance)


Followers = Mapping[int, Sequence[tuple[Relation, float]]]
"""(relation, radius) of the followers in formation of each leader: correction C8's view of the team;
the team leader's own under ``TEAM_LEADER`` (C15 needs every radius)."""

TEAM_LEADER = -1

NO_FOLLOWERS: Followers = MappingProxyType({})


def followers_by_leader(
    team: Iterable[Relation], radii: Mapping[int, float]
) -> dict[int, tuple[tuple[Relation, float], ...]]:
    """Group the team's followers in formation (a leader and a kind) by their leader, once per
    team change, so that a tick's C8 looks at a leader's followers only, not at the whole team."""
    grouped: dict[int, list[tuple[Relation, float]]] = {}
    for mate in team:
        if mate.kind is not None and mate.leader is not None:
            grouped.setdefault(mate.leader, []).append((mate, radii[mate.robot]))
        elif mate.leader is None:
            grouped.setdefault(TEAM_LEADER, []).append((mate, radii[mate.robot]))
    return {leader: tuple(mates) for leader, mates in grouped.items()}


@lru_cache(maxsize=4096)
def follower_place_in_view(sensors: SensorModel, mate: Relation, radius: float, radius_i: float) -> bool:
    """Whether the ring can see the desired place of ``mate`` (radius R), a follower of this robot
    (radius R_i), at all. That place is fixed in this robot's frame (``desired_position`` from
    the pose (0, 0, 0)): worked out once per follower, not per tick (a column follower's place
    lies behind a forward ring)."""
    return in_view(sensors, *desired_position(mate, 0.0, 0.0, 0.0, radius, radius_i), radius)


def _relation_of(followers: Followers, robot: int) -> tuple[Relation, float] | None:
    """(relation, radius) of ``robot`` in the team (None: not in it)."""
    for mates in followers.values():
        for mate, radius in mates:
            if mate.robot == robot:
                return mate, radius
    return None


def co_follower_places(j: LeaderState, leader: int, followers: Followers) -> list[tuple[float, float, float]]:
    """Correction C15: (x, y, R) of the places of the leader's co-followers (the other
    followers of the leader's own leader), laid out from the leader's place (C12; its pose
    when it sends none): the leader's leader's place is that place less the leader's offset
    (section 6's geometry), and the co-followers' places that one plus theirs."""
    found = _relation_of(followers, leader)
    if found is None:
        return []
    relation_j, radius_j = found
    grand = relation_j.leader
    if grand is None:
        return []
    above = _relation_of(followers, grand)
    if above is None:
        return []
    radius_g = above[1]
    place = j.place or Place(x=j.x, y=j.y, phi=j.phi, v=j.v)
    ox, oy = desired_position(relation_j, 0.0, 0.0, place.phi, radius_j, radius_g)
    gx, gy = place.x - ox, place.y - oy
    return [
        (*desired_position(mate, gx, gy, place.phi, radius, radius_g), radius)
        for mate, radius in followers.get(grand, ())
        if mate.robot != leader
    ]


def teammate_places(
    obs: Observation,
    relation: Relation,
    followers: Followers,
    sensors: SensorModel | None = None,
    co_followers: bool = False,
) -> list[tuple[float, float, float]]:
    """(x, y, R) of the desired places this robot can place: those of the team-mates that
    share its leader (from the leader's pose) and of its own followers (from its own pose);
    with ``sensors``, of its own followers only those the ring can see; with
    ``co_followers`` (C15) also its leader's co-followers."""
    j = obs.leader
    places = []
    if j is not None and relation.leader is not None:
        for mate, radius in followers.get(relation.leader, ()):
            if mate.robot != relation.robot:
                places.append((*desired_position(mate, j.x, j.y, j.phi, radius, j.radius), radius))
        if co_followers:
            places += co_follower_places(j, relation.leader, followers)
    for mate, radius in followers.get(relation.robot, ()):
        if sensors is None or follower_place_in_view(sensors, mate, radius, obs.radius):
            places.append((*desired_position(mate, obs.x, obs.y, obs.phi, radius, obs.radius), radius))
    return places


def teammate_mask(
    obs: Observation,
    relation: Relation,
    followers: Followers,
    sensors: SensorModel,
    p: Params,
    sensed: Sequence[int],
) -> set[int]:
    """Correction C8: the sensors of ``sensed`` whose return a team-mate at its desired place
    explains, where that place is clear of the straight path to this follower's own place p_i*
    (section 6).

    Such a return is a team-mate in formation beside the path, not an obstruction of it:
    it keeps its force-let (eq. 11) but does not put the follower in the obstacle regime
    (eqs. 15-16), whose speed d_min / T_2c,obs would otherwise hold it at about v_j,
    short of its place, while the team-mates sit at 0.4 m.
    """
    cleared: set[int] = set()
    j = obs.leader
    if j is None:
        return cleared
    for x_k, y_k, r_k in teammate_places(obs, relation, followers, sensors, p.c15_formation_neighbours):
        predicted = predicted_hits(obs.x, obs.y, obs.phi, obs.radius, sensors, sensed, x_k, y_k, r_k)
        here = explained(obs.ir_m, sensed, predicted, p.place_tolerance)
        if not here:
            continue  # no return of this place (mostly: the place out of the ring's view)
        px, py = desired_position(relation, j.x, j.y, j.phi, obs.radius, j.radius)
        if dyn.segment_distance(x_k, y_k, obs.x, obs.y, px, py) < obs.radius + r_k:
            continue  # the team-mate's place is in the way
        cleared |= here
    return cleared


def decide(
    obs: Observation,
    relation: Relation,
    sensors: SensorModel,
    p: Params,
    xi_heading: float,
    xi_velocity: float,
    followers: Followers = NO_FOLLOWERS,
) -> Decision:
    """Heading dynamics (eq. 14) and path-velocity dynamics (eq. 15) for one tick.

    ``followers``: the team's followers by leader (``followers_by_leader``), for correction C8.
    """
    sensed = [s for s, d in enumerate(obs.ir_m) if d < sensors.range_m]
    masked = 0
    near = dyn.unmasked_gap(obs.v, p.safety_gap, p.c_v)
    if sensed and p.c1_leader_masking and relation.kind in ("column", "oblique") and obs.leader is not None:
        leader_returns = leader_mask(obs, sensors, p, sensed)
        if p.c10_safety_gap:  # C10: a leader within g_safe plus the stopping distance is an obstruction
            # C16: the distance to stop from the speed at which it closes on the leader
            closing = obs.v - obs.leader.v if p.c16_closing_speed else obs.v
            near_leader = dyn.unmasked_gap(closing, p.safety_gap, p.c_v)
            leader_returns = {s for s in leader_returns if obs.ir_m[s] >= near_leader}
        kept = [s for s in sensed if s not in leader_returns]
        masked, sensed = len(sensed) - len(kept), kept

    regime: Literal["leader", "formation", "obstacle"]
    place: Place | None = None
    if relation.leader is None:
        drive, regime = target_drive(obs, p), "leader"
    elif obs.leader is None or relation.kind is None:  # nothing known of the leader, or told
        drive, regime = FormationDrive(0.0, obs.phi, 0.0), "formation"  # to stop: hold still
    else:
        place = relayed_place(relation, obs.leader, obs.radius, p.dt) if p.c12_relayed_places else None
        drive, regime = follower_drive(obs, relation, obs.leader, p, place), "formation"

    f_obstacles = 0.0
    forcelets = []
    obstructed = False
    d_min = math.inf
    d_near = math.inf
    yielding = p.c6_yielding and relation.kind in ("column", "oblique")
    cleared = (
        teammate_mask(obs, relation, followers, sensors, p, sensed)
        if sensed and p.c8_teammate_places and relation.kind in ("column", "oblique")
        else None
    )
    # read once: the loop runs once per sensor with a return
    phi, radius, beta_1, beta_2, delta_zeta = obs.phi, obs.radius, p.beta_1, p.beta2, sensors.sector_width
    c10, c13, psi_formation = p.c10_safety_gap, p.c13_time_to_contact_ahead, drive.direction
    c15, g_safe = p.c15_formation_neighbours, p.safety_gap
    c22, g_stop, v_toward = p.c22_brake_all_round, p.stop_gap, math.inf
    for s in sensed:
        d_s, zeta_s = float(obs.ir_m[s]), sensors.zeta_s[s]
        psi_s = phi + zeta_s
        lambda_s = dyn.obstacle_strength(d_s, beta_1, beta_2)
        sigma_s = dyn.obstacle_range(d_s, delta_zeta, radius)
        at_place = cleared is not None and s in cleared
        if at_place and c15 and d_s >= g_safe:
            continue  # C15: a team-mate at its place beside the path, not an obstruction at all
        f_obstacles += dyn.forcelet(phi, psi_s, lambda_s, sigma_s)
        forcelets.append((psi_s, lambda_s, sigma_s))
        if at_place and not (c10 and d_s < near):
            continue  # C8: a team-mate in formation beside the path, a force-let only
        ahead = dyn.in_obstacle_regime(zeta_s, sigma_s) or (
            yielding and dyn.direction_obstructed(psi_formation, psi_s, sigma_s)
        )
        obstructed = obstructed or ahead
        if (ahead or not c13) and d_s < d_min:  # C13: only what lies ahead sets d_min (eq. 16)
            d_min = d_s
        if d_s < d_near:
            d_near = d_s
        if c22 and (cos_s := math.cos(zeta_s)) > 0.0:  # C22: C20 along the ray to every return
            v_toward = min(v_toward, dyn.brake_speed(d_s, g_stop, p.c_v) / cos_s)

    phi_dot = f_obstacles + drive.rate
    noise = 0.0 if drive.holds_heading else dyn.heading_noise(p.q_heading, p.dt, xi_heading) / p.dt
    omega = dyn.clamp(phi_dot + noise, -p.omega_max, p.omega_max)

    v_d = drive.speed
    if obstructed:
        v_obs = dyn.obstacle_speed(d_min, p.t2c_obs)
        if p.c10_safety_gap:
            v_obs *= dyn.safety_ramp(d_near, p.stop_gap, p.safety_gap)
        v_d = min(drive.speed, v_obs) if p.c2_obstacle_speed_cap else v_obs
        regime = "obstacle"
    v_next = obs.v + p.dt * dyn.velocity_rate(obs.v, v_d, p.c_v)
    v_next += math.sqrt(p.q_velocity * p.dt) * xi_velocity
    v_next = dyn.clamp(v_next, p.v_min, p.v_max)
    if obstructed and p.c20_brake:  # C20: no faster than it can stop from, at once, not by eq. 15
        v_next = min(v_next, max(p.v_min, dyn.brake_speed(d_min, p.stop_gap, p.c_v)))
    v_next = min(v_next, max(p.v_min, v_toward))  # C22: toward no return faster than it stops from
    return Decision(
        omega, v_next, phi_dot, f_obstacles, drive.rate, v_d, regime, masked, drive.attractors, tuple(forcelets), place
    )
