"""The paper's dynamics as pure functions, one per equation (Monteiro & Bicho).

Conventions (design.md section 5): angles in radians wrapped to (-pi, pi],
lengths in metres, time in seconds.  ``phi`` is the robot's heading, ``psi``
a direction in the world frame, ``d`` a gap between bodies (centre distance
minus both radii).  Functions named ``*_rate`` return a contribution to
phi-dot (rad/s) or v-dot (m/s^2).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from protocol.geometry import wrap, wrap_angles

FloatArray = NDArray[np.float64]


def bearing(x_i: float, y_i: float, x_j: float, y_j: float) -> float:
    """psi_ij: the direction at which robot i sees robot j (atan2)."""
    return math.atan2(y_j - y_i, x_j - x_i)


def gap(x_i: float, y_i: float, x_j: float, y_j: float, radius_i: float, radius_j: float) -> float:
    """d_ij: distance between the bodies of i and j (centre distance minus radii)."""
    return math.hypot(x_j - x_i, y_j - y_i) - radius_i - radius_j


# --- 2.1 line (eqs. 1-5) -------------------------------------------------------


def line_desired_direction(psi_ij: float, side: int) -> float:
    """psi_d,ij = psi_ij + s*pi/2: drive parallel to the leader (eq. 3's psi_d, s = +1 in the paper)."""
    return wrap(psi_ij + side * math.pi / 2)


def approach_strength(d_ij: float, d_desired: float, mu: float) -> float:
    """k_app,ij (eq. 4): a sigmoid rising with the gap, 1/2 at d = d_desired."""
    z = (d_ij - d_desired) / mu
    if z < -700.0:
        return 0.0
    return 1.0 / (1.0 + math.exp(-z))


def divert_strength(d_ij: float, d_desired: float, mu: float) -> float:
    """k_div,ij = 1 - k_app,ij (eq. 5)."""
    return 1.0 - approach_strength(d_ij, d_desired, mu)


def approach_rate(phi: float, psi_approach: float, k_i: float, k_app: float) -> float:
    """f_app,ij (eq. 2): attractor at the direction that closes the gap."""
    return -k_i * k_app * math.sin(phi - psi_approach)


def divert_rate(phi: float, psi_divert: float, k_i: float, k_div: float) -> float:
    """f_div,ij (eq. 3): attractor at the direction that opens the gap."""
    return -k_i * k_div * math.sin(phi - psi_divert)


def line_attractor_directions(psi_d: float, delta_psi: float, side: int, side_corrected: bool) -> tuple[float, float]:
    """(psi_approach, psi_divert) of eqs. 2-3.

    As written: psi_d - Delta_psi and psi_d + Delta_psi, right for s = +1 only.
    Correction C4: psi_d - s*Delta_psi and psi_d + s*Delta_psi, so that the
    approach attractor points toward the leader on either side.
    """
    s = side if side_corrected else 1
    return wrap(psi_d - s * delta_psi), wrap(psi_d + s * delta_psi)


def line_rate(
    phi: float,
    psi_ij: float,
    d_ij: float,
    d_desired: float,
    side: int,
    k_i: float,
    delta_psi: float,
    mu: float,
    side_corrected: bool = True,
) -> float:
    """f_line,ij = f_app + f_div (eq. 1), with psi_d = psi_ij + s*pi/2."""
    psi_d = line_desired_direction(psi_ij, side)
    psi_approach, psi_divert = line_attractor_directions(psi_d, delta_psi, side, side_corrected)
    k_app = approach_strength(d_ij, d_desired, mu)
    return approach_rate(phi, psi_approach, k_i, k_app) + divert_rate(phi, psi_divert, k_i, 1.0 - k_app)


def line_resultant_attractor(
    psi_ij: float,
    d_ij: float,
    d_desired: float,
    side: int,
    delta_psi: float,
    mu: float,
    side_corrected: bool = True,
) -> float:
    """The single attractor of eq. 1: zero of f_line with negative slope.

    f_app + f_div = -(k_app sin(phi - a) + k_div sin(phi - b)) is one sinusoid
    -A sin(phi - phase); its attractor is at ``phase``.
    """
    psi_d = line_desired_direction(psi_ij, side)
    a, b = line_attractor_directions(psi_d, delta_psi, side, side_corrected)
    k_app = approach_strength(d_ij, d_desired, mu)
    k_div = 1.0 - k_app
    return math.atan2(k_app * math.sin(a) + k_div * math.sin(b), k_app * math.cos(a) + k_div * math.cos(b))


# --- 2.2 column (eq. 6) -------------------------------------------------------


def column_rate(phi: float, psi_ij: float, k_col: float) -> float:
    """f_col,ij (eq. 6): attractor at the leader's direction psi_ij."""
    return -k_col * math.sin(phi - psi_ij)


# --- 2.3 oblique (eqs. 7-9) ---------------------------------------------------


def virtual_gap(d_desired: float, theta: float, radius_i: float, radius_j: float) -> float:
    """d_vd,ij (eq. 7): desired gap to the virtual leader, (d_d + R_i + R_j) cos(theta) - R_i - R_j.

    Raises ValueError when it is negative (|theta| > acos((R_i + R_j)/D)): the
    follower would have to sit inside its virtual leader.
    """
    centre_distance = d_desired + radius_i + radius_j
    d_vd = centre_distance * math.cos(theta) - radius_i - radius_j
    if d_vd < 0:
        limit = math.degrees(math.acos(min(1.0, (radius_i + radius_j) / centre_distance)))
        raise ValueError(
            f"oblique relation d={d_desired} m, theta={math.degrees(theta):.1f} deg gives a "
            f"negative virtual gap d_vd={d_vd:.3f} m (eq. 7): use |theta| <= {limit:.1f} deg "
            f"or a larger d"
        )
    return d_vd


def virtual_leader_position(
    x_j: float,
    y_j: float,
    phi_j: float,
    d_desired: float,
    theta: float,
    radius_i: float,
    radius_j: float,
) -> tuple[float, float]:
    """The virtual leader beside robot j (Fig. 5): p_j + D sin(theta) n(phi_j).

    n = (-sin phi_j, cos phi_j) is the leader's left normal and D = d_d + R_i + R_j
    the desired centre distance (eq. 9 with the radii, as eq. 7 reads).
    """
    offset = (d_desired + radius_i + radius_j) * math.sin(theta)
    return x_j - offset * math.sin(phi_j), y_j + offset * math.cos(phi_j)


def virtual_leader_direction(
    x_i: float,
    y_i: float,
    x_j: float,
    y_j: float,
    phi_j: float,
    d_desired: float,
    theta: float,
    radius_i: float,
    radius_j: float,
) -> float:
    """psi_v,ij (eq. 9): the direction at which robot i sees its virtual leader."""
    x_v, y_v = virtual_leader_position(x_j, y_j, phi_j, d_desired, theta, radius_i, radius_j)
    return math.atan2(y_v - y_i, x_v - x_i)


def oblique_rate(phi: float, psi_v: float, k_oblique: float) -> float:
    """f_oblique,ij (eq. 8): a column toward the virtual leader."""
    return -k_oblique * math.sin(phi - psi_v)


# --- 3 obstacles (eqs. 10-13) -------------------------------------------------


def obstacle_strength(d_s: float, beta1: float, beta2: float) -> float:
    """lambda_obs,s = beta_1 exp(-d_s / beta_2) (eq. 12)."""
    return beta1 * math.exp(-d_s / beta2)


def obstacle_range(d_s: float, delta_zeta: float, radius: float) -> float:
    """sigma_s = atan(tan(Delta_zeta/2) + R/(R + d_s)) (eq. 13): the angular reach of a force-let."""
    return math.atan(math.tan(delta_zeta / 2) + radius / (radius + d_s))


def forcelet(phi: float, psi_s: float, lambda_s: float, sigma_s: float) -> float:
    """f_obs,s (eq. 11): a repeller at psi_s of strength lambda_s and range sigma_s."""
    diff = wrap(phi - psi_s)
    return lambda_s * diff * math.exp(-(diff * diff) / (2 * sigma_s * sigma_s))


def forcelet_field(phi: FloatArray, psi_s: FloatArray, lambda_s: FloatArray, sigma_s: FloatArray) -> FloatArray:
    """Sum of eq. 11's force-lets sampled over headings ``phi`` (Fig. 7's plots)."""
    diff = wrap_angles(phi[:, None] - psi_s[None, :])
    result: FloatArray = np.sum(lambda_s * diff * np.exp(-(diff**2) / (2 * sigma_s**2)), axis=1)
    return result


def heading_noise(q: float, dt: float, xi: float) -> float:
    """The Euler-Maruyama increment of f_stoch = sqrt(Q) xi_n (eq. 14): sqrt(Q dt) xi."""
    return math.sqrt(q * dt) * xi


# --- team leader ---------------------------------------------------------------


def target_rate(phi: float, psi_tar: float, lambda_tar: float) -> float:
    """The team leader's target attractor: -lambda_tar sin(phi - psi_tar)."""
    return -lambda_tar * math.sin(phi - psi_tar)


def target_speed(d_tar: float, v_cruise: float, t2c_tar: float) -> float:
    """The team leader's desired speed: min(v_cruise, d_tar / T_2c,tar)."""
    return min(v_cruise, d_tar / t2c_tar)


# --- 4 path velocity (eqs. 15-18) ---------------------------------------------


def in_obstacle_regime(zeta_s: float, sigma_s: float) -> bool:
    """gamma_obs of eq. 15 for one sensed obstruction: the heading lies within its range."""
    return abs(zeta_s) < sigma_s


def direction_obstructed(psi_formation: float, psi_s: float, sigma_s: float) -> bool:
    """Correction C6: the formation attractor's direction lies within sigma_s of an obstruction."""
    return abs(wrap(psi_formation - psi_s)) < sigma_s


def behind_point(x_j: float, y_j: float, phi_j: float, centre: float) -> tuple[float, float]:
    """p_j - D h_j: the point a line follower makes for while its leader stands across the
    straight path to its place (C11), so that it passes behind the leader."""
    return x_j - centre * math.cos(phi_j), y_j - centre * math.sin(phi_j)


def segment_distance(x: float, y: float, x_a: float, y_a: float, x_b: float, y_b: float) -> float:
    """Distance from the point (x, y) to the segment from (x_a, y_a) to (x_b, y_b)."""
    ux, uy = x_b - x_a, y_b - y_a
    length2 = ux * ux + uy * uy
    t = 0.0 if length2 == 0 else clamp(((x - x_a) * ux + (y - y_a) * uy) / length2, 0.0, 1.0)
    return math.hypot(x - x_a - t * ux, y - y_a - t * uy)


def obstacle_speed(d_min: float, t2c_obs: float) -> float:
    """v_d = d_min / T_2c,obs (eq. 16): a constant time to contact with the nearest obstruction."""
    return d_min / t2c_obs


def unmasked_gap(v: float, g_safe: float, c_v: float) -> float:
    """Correction C10: the gap within which no return is masked, g_safe plus the distance
    max(v, 0) / c_v that eq. 15's first-order speed needs to come to a stop."""
    return g_safe + max(v, 0.0) / c_v


def safety_ramp(d_min: float, g_stop: float, g_safe: float) -> float:
    """Correction C10's factor on eq. 16: 1 beyond g_safe, falling linearly to 0 at g_stop,
    so that a robot stands g_stop off an obstruction instead of creeping into it."""
    return clamp((d_min - g_stop) / (g_safe - g_stop), 0.0, 1.0)


def brake_speed(d_min: float, g_stop: float, c_v: float) -> float:
    """Correction C20: the fastest speed from which eq. 15's first-order decay, at rate c_v,
    stops within the gap d_min (eq. 16's, the nearest obstruction ahead) left above g_stop:
    c_v max(d_min - g_stop, 0)."""
    return c_v * max(d_min - g_stop, 0.0)


def column_speed(v_j: float, d_i: float, d_desired: float, t2c: float, continuous: bool = True) -> float:
    """v_d for column and oblique followers (eq. 17).

    As written: v_j - (d_d - d)/T_2c if d >= d_d, else -v_j - (d_d - d)/T_2c.
    Correction C5 (continuous): the first branch everywhere.
    """
    if continuous or d_i >= d_desired:
        return v_j - (d_desired - d_i) / t2c
    return -v_j - (d_desired - d_i) / t2c


def along_track_lag(x_i: float, y_i: float, x_j: float, y_j: float, phi_j: float) -> float:
    """a = (p_j - p_i) . h_j: how far the leader is ahead along its heading (C3)."""
    return (x_j - x_i) * math.cos(phi_j) + (y_j - y_i) * math.sin(phi_j)


def line_speed(v_j: float, lag: float, t2c_line: float, along_track: bool = True) -> float:
    """v_d for a line follower: v_j (eq. 18); with correction C3, v_j + a / T_2c,line."""
    return v_j + lag / t2c_line if along_track else v_j


def homing_speed(v_place: float, e_place: float, t2c: float) -> float:
    """v_d for a follower homing on its place (C12): v_place + e / T_2c, eq. 17's gap keeping
    with the place, e metres away and moving at v_place, in the leader's stead."""
    return v_place + e_place / t2c


def clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def velocity_rate(v: float, v_d: float, c_v: float) -> float:
    """v-dot = -c_v (v - v_d): the attractor at v_d of eq. 15."""
    return -c_v * (v - v_d)
