"""The paper's equations (agents/dynamics.py) and one tick of agents/controller.decide.

Every expected value is computed by hand here (the arithmetic is written out),
never by calling the function under test.  Numbers: d = 0.5 m, R = 0.1 m,
so D = d + 2R = 0.7 m; Delta_psi = pi/4; mu = 0.1 m (design.md 5.1).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from agents import dynamics as dyn
from agents.controller import Decision, LeaderState, Observation, SensorModel, decide
from agents.formations import column, leader, line
from agents.params import Params
from agents.sensing import predicted_disc_readings, ray_offsets
from protocol.messages import Relation, SensorSpec

SETTINGS = settings(max_examples=200, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])

PI = math.pi
E = math.e
D_D, MU, DELTA, K_I = 0.5, 0.1, PI / 4, 2.0
R = 0.1
SQRT3 = math.sqrt(3.0)
SQRT2 = math.sqrt(2.0)
# k_app at d_d + mu: 1 / (1 + e^-1) = e / (1 + e); at d_d - mu: 1 / (1 + e).
K_APP_PLUS = E / (1 + E)
K_APP_MINUS = 1 / (1 + E)
# With Delta_psi = pi/4 the resultant attractor sits at psi_d - s*atan(k_app - k_div)
# (derivation in test_line_attractor_closed_form); at d_d +- mu,
# k_app - k_div = +-(e - 1)/(e + 1) = +-tanh(1/2).
SHIFT_1MU = math.atan((E - 1) / (E + 1))


def _angle_close(a: float, b: float, tol: float = 1e-9) -> bool:
    return abs(math.remainder(a - b, 2 * PI)) <= tol


def _attractors(f: Callable[[float], float], n: int = 3600) -> list[float]:
    """Zeros of a 2pi-periodic f with negative slope (f goes + to -), found by grid + Brent."""
    phis = np.linspace(-PI, PI, n + 1)
    vals = [f(float(p)) for p in phis]
    roots: list[float] = []
    for k in range(n):
        if vals[k] > 0 >= vals[k + 1]:
            root = float(brentq(f, float(phis[k]), float(phis[k + 1]), xtol=1e-14, rtol=1e-15))
            roots.append(root)
    return roots


# --- wrap, bearing, gap -------------------------------------------------------


@SETTINGS
@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_wrap_range_and_congruence(angle: float) -> None:
    w = dyn.wrap(angle)
    assert -PI < w <= PI
    # angle - w is a whole number of turns (up to rounding of the subtraction)
    turns = (angle - w) / (2 * PI)
    assert abs(turns - round(turns)) <= 1e-9 * max(1.0, abs(turns))


def test_wrap_edges() -> None:
    assert dyn.wrap(PI) == PI
    assert dyn.wrap(-PI) == PI  # -pi is outside (-pi, pi]
    assert dyn.wrap(0.0) == 0.0
    assert dyn.wrap(2 * PI + 0.25) == pytest.approx(0.25, abs=1e-15)
    assert dyn.wrap(-2 * PI - 0.25) == pytest.approx(-0.25, abs=1e-15)
    assert dyn.wrap(3 * PI / 2) == pytest.approx(-PI / 2, abs=1e-15)


def test_bearing_and_gap() -> None:
    assert dyn.bearing(0.0, 0.0, 1.0, 0.0) == 0.0
    assert dyn.bearing(0.0, 0.0, 0.0, 2.0) == pytest.approx(PI / 2)
    assert dyn.bearing(1.0, 1.0, 0.0, 0.0) == pytest.approx(-3 * PI / 4)
    # centre distance 5 (3-4-5 triangle) minus radii 0.1 + 0.2
    assert dyn.gap(0.0, 0.0, 3.0, 4.0, 0.1, 0.2) == pytest.approx(4.7, abs=1e-12)


# --- eqs. 4-5 ---------------------------------------------------------------


def test_eq4_approach_strength() -> None:
    assert dyn.approach_strength(D_D, D_D, MU) == 0.5
    assert dyn.approach_strength(D_D + MU, D_D, MU) == pytest.approx(K_APP_PLUS, rel=1e-12)
    assert dyn.approach_strength(D_D - MU, D_D, MU) == pytest.approx(K_APP_MINUS, rel=1e-12)
    assert dyn.approach_strength(D_D + MU, D_D, MU) == pytest.approx(0.7310585786300049, rel=1e-12)  # e/(1+e)
    # far away: saturates to 1; deep inside: 0 (no overflow)
    assert dyn.approach_strength(D_D + 100.0, D_D, MU) == 1.0
    assert dyn.approach_strength(D_D - 100.0, D_D, MU) == 0.0


def test_eq5_divert_strength() -> None:
    assert dyn.divert_strength(D_D, D_D, MU) == 0.5
    assert dyn.divert_strength(D_D + MU, D_D, MU) == pytest.approx(1 / (1 + E), rel=1e-12)
    assert dyn.divert_strength(D_D - MU, D_D, MU) == pytest.approx(E / (1 + E), rel=1e-12)


# --- eqs. 2-3 ---------------------------------------------------------------


def test_eq2_eq3_rates() -> None:
    # f_app = -k_i k_app sin(phi - psi_app): phi = pi/3, psi_app = 0, k_i = 2, k_app = 1/4
    # = -2 * 0.25 * sin(pi/3) = -sqrt(3)/4
    assert dyn.approach_rate(PI / 3, 0.0, 2.0, 0.25) == pytest.approx(-SQRT3 / 4, rel=1e-12)
    # f_div = -k_i k_div sin(phi - psi_div): phi = pi/3, psi_div = pi/2, k_div = 3/4
    # = -2 * 0.75 * sin(-pi/6) = +0.75
    assert dyn.divert_rate(PI / 3, PI / 2, 2.0, 0.75) == pytest.approx(0.75, rel=1e-12)
    # each vanishes at its own attractor
    assert dyn.approach_rate(0.4, 0.4, 2.0, 1.0) == 0.0
    assert dyn.divert_rate(-1.0, -1.0, 2.0, 1.0) == 0.0


def test_line_desired_direction() -> None:
    assert dyn.line_desired_direction(0.3, 1) == pytest.approx(0.3 + PI / 2)
    assert dyn.line_desired_direction(0.3, -1) == pytest.approx(0.3 - PI / 2)
    # wrapped: psi_ij = 3 (rad) + pi/2 = 4.5708 -> 4.5708 - 2 pi = -1.7124
    assert dyn.line_desired_direction(3.0, 1) == pytest.approx(3.0 + PI / 2 - 2 * PI)


def test_line_attractor_directions() -> None:
    psi_d = 0.2
    assert dyn.line_attractor_directions(psi_d, DELTA, 1, True) == pytest.approx((0.2 - PI / 4, 0.2 + PI / 4))
    assert dyn.line_attractor_directions(psi_d, DELTA, 1, False) == pytest.approx((0.2 - PI / 4, 0.2 + PI / 4))
    # C4: for s = -1 the approach attractor is psi_d + Delta_psi
    assert dyn.line_attractor_directions(psi_d, DELTA, -1, True) == pytest.approx((0.2 + PI / 4, 0.2 - PI / 4))
    # literal: the same offsets whatever the side
    assert dyn.line_attractor_directions(psi_d, DELTA, -1, False) == pytest.approx((0.2 - PI / 4, 0.2 + PI / 4))


# --- eq. 1 ------------------------------------------------------------------

PSI_IJ = 0.4  # the leader's direction as seen by the follower


def _line_f(d: float, side: int, corrected: bool = True) -> Callable[[float], float]:
    def f(phi: float) -> float:
        return dyn.line_rate(phi, PSI_IJ, d, D_D, side, K_I, DELTA, MU, corrected)

    return f


@pytest.mark.parametrize("side", [1, -1])
def test_eq1_at_desired_distance_attractor_is_psi_d(side: int) -> None:
    psi_d = PSI_IJ + side * PI / 2
    resultant = dyn.line_resultant_attractor(PSI_IJ, D_D, D_D, side, DELTA, MU, True)
    assert _angle_close(resultant, psi_d)
    roots = _attractors(_line_f(D_D, side))
    assert len(roots) == 1  # one attractor (and one repeller) from the superposition
    assert _angle_close(roots[0], psi_d, 1e-9)
    # at psi_d the field vanishes: k_app = k_div = 1/2 and sin(+Delta) = -sin(-Delta)
    assert _line_f(D_D, side)(psi_d) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("side", [1, -1])
@pytest.mark.parametrize("sign", [1, -1])
def test_eq1_attractor_moves_toward_leader_when_far_away_from_it_when_close(side: int, sign: int) -> None:
    d = D_D + sign * MU
    psi_d = PSI_IJ + side * PI / 2
    # Hand value: attractor = psi_d - s*sign*atan(tanh(1/2)), i.e. rotated toward psi_ij
    # (by 0.4332 rad) when the follower is too far (sign = +1), away when too close.
    expected = psi_d - side * sign * SHIFT_1MU
    resultant = dyn.line_resultant_attractor(PSI_IJ, d, D_D, side, DELTA, MU, True)
    assert _angle_close(resultant, expected)
    roots = _attractors(_line_f(d, side))
    assert len(roots) == 1
    assert _angle_close(roots[0], expected, 1e-9)
    offset_from_leader = abs(dyn.wrap(resultant - PSI_IJ))
    if sign > 0:
        assert offset_from_leader == pytest.approx(PI / 2 - SHIFT_1MU, abs=1e-9)
        assert offset_from_leader < PI / 2
    else:
        assert offset_from_leader == pytest.approx(PI / 2 + SHIFT_1MU, abs=1e-9)
        assert offset_from_leader > PI / 2
    # gap rate of a follower heading along the attractor beside a leader driving along psi_d:
    # d' = -v cos(phi - psi_ij): negative when too far, positive when too close -> stable gap.
    d_rate = -math.cos(resultant - PSI_IJ)
    assert d_rate * sign < 0


def test_eq1_literal_side_minus_one_approach_points_away_from_leader() -> None:
    """Without C4, s = -1: the 'approach' attractor and the far-away resultant point away (bug C4 fixes)."""
    side = -1
    psi_d = PSI_IJ - PI / 2
    psi_app, psi_div = dyn.line_attractor_directions(psi_d, DELTA, side, False)
    # psi_app = psi_ij - pi/2 - pi/4 = psi_ij - 3pi/4: 135 deg off the leader's direction
    assert _angle_close(psi_app, PSI_IJ - 3 * PI / 4)
    assert abs(dyn.wrap(psi_app - PSI_IJ)) > PI / 2
    # and the "divert" attractor psi_ij - pi/4 points toward the leader
    assert abs(dyn.wrap(psi_div - PSI_IJ)) < PI / 2
    # too far (d = d_d + mu): the literal resultant turns further away, to psi_d - atan(tanh 1/2)
    far = dyn.line_resultant_attractor(PSI_IJ, D_D + MU, D_D, side, DELTA, MU, False)
    assert _angle_close(far, psi_d - SHIFT_1MU)
    assert abs(dyn.wrap(far - PSI_IJ)) == pytest.approx(PI / 2 + SHIFT_1MU, abs=1e-9)
    roots = _attractors(_line_f(D_D + MU, side, corrected=False))
    assert len(roots) == 1 and _angle_close(roots[0], far, 1e-9)
    # d' = -v cos(attractor - psi_ij) > 0 while too far: the distance equilibrium repels
    assert -math.cos(far - PSI_IJ) > 0
    # corrected, the same situation closes the gap
    fixed = dyn.line_resultant_attractor(PSI_IJ, D_D + MU, D_D, side, DELTA, MU, True)
    assert -math.cos(fixed - PSI_IJ) < 0


def test_eq1_line_rate_value() -> None:
    # s = +1, d = d_d: psi_d = 0.4 + pi/2; at phi = psi_d + pi/2 (= psi_ij + pi):
    # f = -2 * 1/2 * [sin(pi/2 + pi/4) + sin(pi/2 - pi/4)] = -(cos(pi/4) + cos(pi/4)) = -sqrt(2)
    phi = PSI_IJ + PI
    assert dyn.line_rate(phi, PSI_IJ, D_D, D_D, 1, K_I, DELTA, MU) == pytest.approx(-SQRT2, rel=1e-12)


@SETTINGS
@given(
    psi_ij=st.floats(min_value=-PI, max_value=PI),
    side=st.sampled_from([-1, 1]),
    delta=st.floats(min_value=0.05, max_value=1.5),
    d_d=st.floats(min_value=0.05, max_value=2.0),
    mu=st.floats(min_value=0.01, max_value=0.5),
)
def test_line_attractor_closed_form_continuous_and_monotone(
    psi_ij: float, side: int, delta: float, d_d: float, mu: float
) -> None:
    """As d goes from d_d - 5 mu to d_d + 5 mu the attractor turns monotonically from
    psi_d + s*Delta_psi toward psi_d - s*Delta_psi, continuously.

    Hand derivation: in the frame of psi_d the two unit attractors weigh
    k_app (cos D, -s sin D) + k_div (cos D, s sin D) = (cos D, s sin D (k_div - k_app)),
    with k_app - k_div = tanh(z/2), z = (d - d_d)/mu; so the attractor offset is
    -s atan(tan(D) tanh(z/2)), whose slope in z is at most tan(D)/2.
    """
    psi_d = psi_ij + side * PI / 2
    zs = np.linspace(-5.0, 5.0, 201)
    offsets = []
    from_leader = []
    for z in zs:
        d = d_d + mu * float(z)
        attractor = dyn.line_resultant_attractor(psi_ij, d, d_d, side, delta, mu, True)
        offset = dyn.wrap(attractor - psi_d)
        zz = (d - d_d) / mu
        assert offset == pytest.approx(-side * math.atan(math.tan(delta) * math.tanh(zz / 2)), abs=1e-9)
        assert abs(offset) < delta  # strictly between the two contributions' attractors
        offsets.append(side * offset)
        from_leader.append(abs(dyn.wrap(attractor - psi_ij)))
    steps = np.diff(np.array(offsets))
    assert np.all(steps <= 1e-12)  # s*offset never increases: monotone rotation
    assert offsets[0] > 0 > offsets[-1]  # from the divert side to the approach side
    assert np.max(np.abs(steps)) <= math.tan(delta) / 2 * (zs[1] - zs[0]) + 1e-9  # continuity
    assert np.all(np.diff(np.array(from_leader)) <= 1e-12)  # turns toward the leader as d grows
    assert offsets[0] == pytest.approx(math.atan(math.tan(delta) * math.tanh(2.5)), abs=1e-9)


# --- eq. 6 ------------------------------------------------------------------


def test_eq6_column_rate() -> None:
    assert dyn.column_rate(PI / 2, 0.0, 2.0) == pytest.approx(-2.0)  # -2 sin(pi/2)
    assert dyn.column_rate(PI / 6, PI / 2, 2.0) == pytest.approx(SQRT3)  # -2 sin(-pi/3)
    assert dyn.column_rate(0.1, 0.1, 2.0) == 0.0
    # attractor at psi_ij: negative slope there (-k_col)
    h = 1e-6
    slope = (dyn.column_rate(0.1 + h, 0.1, 2.0) - dyn.column_rate(0.1 - h, 0.1, 2.0)) / (2 * h)
    assert slope == pytest.approx(-2.0, rel=1e-6)


# --- eqs. 7-9 ---------------------------------------------------------------


def test_eq7_virtual_gap() -> None:
    # (0.5 + 0.2) cos(pi/4) - 0.2 = 0.7/sqrt(2) - 0.2 = 0.294974746830583
    assert dyn.virtual_gap(0.5, PI / 4, R, R) == pytest.approx(0.7 / SQRT2 - 0.2, rel=1e-12)
    assert dyn.virtual_gap(0.5, PI / 4, R, R) == pytest.approx(0.294974746830583, rel=1e-12)
    # theta = 0: the virtual leader is the leader
    assert dyn.virtual_gap(0.5, 0.0, R, R) == pytest.approx(0.5, rel=1e-12)
    # pi/3 with unequal radii: (0.5 + 0.3) * 1/2 - 0.3 = 0.1
    assert dyn.virtual_gap(0.5, PI / 3, 0.1, 0.2) == pytest.approx(0.1, abs=1e-12)


def test_eq7_negative_virtual_gap_is_rejected() -> None:
    # 0.7 cos(80 deg) - 0.2 = 0.1216 - 0.2 = -0.078 < 0; the limit is acos(0.2/0.7) = 73.4 deg
    with pytest.raises(ValueError, match=r"negative virtual gap") as info:
        dyn.virtual_gap(0.5, math.radians(80), R, R)
    message = str(info.value)
    assert "80.0 deg" in message
    assert f"{math.degrees(math.acos(0.2 / 0.7)):.1f}" in message  # "73.4"
    with pytest.raises(ValueError, match=r"negative virtual gap"):
        dyn.virtual_gap(0.5, math.radians(-80), R, R)


def test_eq9_virtual_leader_position_and_direction() -> None:
    # leader at (1, 2) heading 30 deg; n = (-sin 30, cos 30) = (-1/2, sqrt(3)/2)
    # offset D sin(theta) = 0.7 * sin(30 deg) = 0.35
    x_j, y_j, phi_j, theta = 1.0, 2.0, math.radians(30), PI / 6
    xv, yv = dyn.virtual_leader_position(x_j, y_j, phi_j, 0.5, theta, R, R)
    assert xv == pytest.approx(1.0 - 0.35 * 0.5, abs=1e-12)  # 0.825
    assert yv == pytest.approx(2.0 + 0.35 * SQRT3 / 2, abs=1e-12)  # 2.303108891324553
    # D sin(theta), not d_d sin(theta) (design 5.1): 0.35 from the leader, not 0.25
    assert math.hypot(xv - x_j, yv - y_j) == pytest.approx(0.35, abs=1e-12)
    # the direction from robot i at (0.2, -0.4)
    psi_v = dyn.virtual_leader_direction(0.2, -0.4, x_j, y_j, phi_j, 0.5, theta, R, R)
    assert psi_v == pytest.approx(math.atan2(2.0 + 0.35 * SQRT3 / 2 + 0.4, 0.825 - 0.2), abs=1e-12)


@pytest.mark.parametrize("phi_j", [math.radians(30), -2.0, 3.0])
def test_eq9_literal_form_with_zero_radii(phi_j: float) -> None:
    """With R = 0 the position-based psi_v is the paper's eq. 9 written with d_ij, psi_ij."""
    x_i, y_i, x_j, y_j, d_d, theta = 0.3, -0.2, 1.5, 0.9, 0.5, PI / 4
    d_ij = math.hypot(x_j - x_i, y_j - y_i)
    psi_ij = math.atan2(y_j - y_i, x_j - x_i)
    numerator = d_ij * math.sin(psi_ij) + d_d * math.sin(theta) * math.cos(phi_j)
    denominator = d_ij * math.cos(psi_ij) - d_d * math.sin(theta) * math.sin(phi_j)
    literal = math.atan2(numerator, denominator)
    got = dyn.virtual_leader_direction(x_i, y_i, x_j, y_j, phi_j, d_d, theta, 0.0, 0.0)
    assert _angle_close(got, literal, 1e-12)


def test_eq8_oblique_rate() -> None:
    assert dyn.oblique_rate(0.0, PI / 2, 2.0) == pytest.approx(2.0)  # -2 sin(-pi/2)
    assert dyn.oblique_rate(1.0, 1.0, 2.0) == 0.0
    assert dyn.oblique_rate(PI / 4, 0.0, 3.0) == pytest.approx(-3.0 / SQRT2)


# --- eqs. 11-13 -------------------------------------------------------------


def test_eq11_forcelet_is_a_repeller() -> None:
    psi_s, lam, sigma = 0.3, 2.0, 0.4
    assert dyn.forcelet(psi_s, psi_s, lam, sigma) == 0.0
    # phi - psi_s = +0.05: f = 2 * 0.05 * exp(-0.05^2 / (2 * 0.16)) = 0.1 exp(-0.0078125) > 0
    plus = dyn.forcelet(psi_s + 0.05, psi_s, lam, sigma)
    assert plus == pytest.approx(0.1 * math.exp(-0.0078125), rel=1e-12)
    assert plus > 0  # pushes phi further above psi_s
    minus = dyn.forcelet(psi_s - 0.05, psi_s, lam, sigma)
    assert minus == pytest.approx(-0.1 * math.exp(-0.0078125), rel=1e-12)
    assert minus < 0  # pushes phi further below psi_s
    # positive slope at psi_s: a repeller (slope = lambda)
    h = 1e-7
    slope = (dyn.forcelet(psi_s + h, psi_s, lam, sigma) - dyn.forcelet(psi_s - h, psi_s, lam, sigma)) / (2 * h)
    assert slope == pytest.approx(lam, rel=1e-6)
    # the difference is wrapped: 2 pi + 0.05 above psi_s acts like 0.05
    assert dyn.forcelet(psi_s + 2 * PI + 0.05, psi_s, lam, sigma) == pytest.approx(plus, rel=1e-9)


@pytest.mark.parametrize("sigma", [0.25, 0.4, 1.0])
def test_eq11_forcelet_magnitude_peaks_at_sigma(sigma: float) -> None:
    # d/dx [x exp(-x^2 / 2 sigma^2)] = exp(...)(1 - x^2/sigma^2) = 0 at x = sigma
    psi_s, lam = -0.7, 1.5
    xs = np.linspace(1e-4, PI, 31_416)
    step = float(xs[1] - xs[0])
    up = np.array([dyn.forcelet(psi_s + float(x), psi_s, lam, sigma) for x in xs])
    down = np.array([dyn.forcelet(psi_s - float(x), psi_s, lam, sigma) for x in xs])
    assert float(xs[np.argmax(up)]) == pytest.approx(sigma, abs=step)
    assert float(xs[np.argmin(down)]) == pytest.approx(sigma, abs=step)
    # peak value lambda sigma e^-1/2
    assert float(np.max(up)) == pytest.approx(lam * sigma * math.exp(-0.5), rel=1e-6)


def test_forcelet_field_sums_forcelets() -> None:
    phi = np.array([0.0, 0.5])
    psi_s = np.array([0.2, -0.3])
    lam = np.array([1.0, 2.0])
    sig = np.array([0.5, 0.4])

    def one(x: float, sg: float, lm: float) -> float:  # x exp(-x^2/2 sg^2), by hand
        return lm * x * math.exp(-x * x / (2 * sg * sg))

    expected = [
        one(0.0 - 0.2, 0.5, 1.0) + one(0.0 + 0.3, 0.4, 2.0),
        one(0.5 - 0.2, 0.5, 1.0) + one(0.5 + 0.3, 0.4, 2.0),
    ]
    assert dyn.forcelet_field(phi, psi_s, lam, sig) == pytest.approx(expected, rel=1e-12)


def test_forcelet_field_matches_forcelet_at_the_antipode() -> None:
    # phi - psi_s = pi exactly: forcelet = 1 * pi * exp(-pi^2 / 2) = +0.0226 (wrap(pi) = pi)
    expected = PI * math.exp(-PI * PI / 2)
    assert dyn.forcelet(PI, 0.0, 1.0, 1.0) == pytest.approx(expected, rel=1e-12)
    field = dyn.forcelet_field(np.array([PI]), np.array([0.0]), np.array([1.0]), np.array([1.0]))
    assert float(field[0]) == pytest.approx(expected, rel=1e-12)


def test_eq12_obstacle_strength() -> None:
    beta1, beta2 = 1 / (3.5 * 0.05), 0.2  # beta1 = 5.714285714 /s
    assert dyn.obstacle_strength(0.0, beta1, beta2) == pytest.approx(beta1)
    # d_s = beta2: beta1 / e = 5.714285714 / 2.718281828 = 2.1021682
    assert dyn.obstacle_strength(0.2, beta1, beta2) == pytest.approx(beta1 / E, rel=1e-12)
    assert dyn.obstacle_strength(0.2, beta1, beta2) == pytest.approx(2.10216823, rel=1e-8)
    assert dyn.obstacle_strength(0.4, beta1, beta2) == pytest.approx(beta1 / E**2, rel=1e-12)


def test_eq13_obstacle_range() -> None:
    # d_s = 0.1, Delta_zeta = pi/10, R = 0.1: atan(tan(pi/20) + 0.1/0.2) = atan(0.158384 + 0.5)
    assert math.tan(PI / 20) == pytest.approx(0.15838444032453627, rel=1e-14)
    assert dyn.obstacle_range(0.1, PI / 10, R) == pytest.approx(math.atan(0.15838444032453627 + 0.5), rel=1e-12)
    # touching: atan(tan(pi/20) + 1)
    assert dyn.obstacle_range(0.0, PI / 10, R) == pytest.approx(math.atan(1.15838444032453627), rel=1e-12)
    # far away: only the half sector remains
    assert dyn.obstacle_range(1e9, PI / 10, R) == pytest.approx(PI / 20, rel=1e-6)


# --- noise ------------------------------------------------------------------


def test_heading_noise_scales_with_sqrt_dt() -> None:
    q, dt, xi = 0.005, 0.05, 1.3
    assert dyn.heading_noise(q, 4 * dt, xi) / dyn.heading_noise(q, dt, xi) == 2.0
    # sqrt(0.005 * 0.05) = sqrt(2.5e-4) = 0.015811388
    assert dyn.heading_noise(q, dt, 1.0) == pytest.approx(0.015811388300841896, rel=1e-12)
    assert dyn.heading_noise(q, dt, -1.0) == -dyn.heading_noise(q, dt, 1.0)
    for x in (-3.0, 0.0, 2.5):
        assert dyn.heading_noise(0.0, dt, x) == 0.0


# --- team leader ----------------------------------------------------------------


def test_target_rate_and_speed() -> None:
    assert dyn.target_rate(0.0, PI / 2, 1.0) == pytest.approx(1.0)  # -sin(-pi/2)
    assert dyn.target_rate(PI / 2, 0.0, 0.5) == pytest.approx(-0.5)
    assert dyn.target_rate(0.7, 0.7, 1.0) == 0.0
    assert dyn.target_speed(2.0, 0.2, 5.0) == 0.2  # min(0.2, 2/5 = 0.4)
    assert dyn.target_speed(0.5, 0.2, 5.0) == pytest.approx(0.1)  # min(0.2, 0.5/5)


# --- eqs. 15-18 -------------------------------------------------------------


def test_regime_predicates() -> None:
    assert dyn.in_obstacle_regime(0.1, 0.2)
    assert dyn.in_obstacle_regime(-0.1, 0.2)
    assert not dyn.in_obstacle_regime(0.3, 0.2)
    assert not dyn.in_obstacle_regime(-0.3, 0.2)
    # C6: compared across the branch cut: (pi - 0.05) - (-pi + 0.05) wraps to -0.1
    assert dyn.direction_obstructed(PI - 0.05, -PI + 0.05, 0.2)
    assert not dyn.direction_obstructed(0.0, 0.5, 0.2)


def test_eq16_obstacle_speed() -> None:
    assert dyn.obstacle_speed(0.3, 2.0) == pytest.approx(0.15)
    assert dyn.obstacle_speed(0.6, 2.0) == pytest.approx(0.3)


def test_eq17_literal_both_branches_and_jump() -> None:
    v_j, d_d, t2c = 0.2, 0.5, 2.0
    # d >= d_d: v_j - (d_d - d)/T2c: d = 0.7 -> 0.2 + 0.1 = 0.3; d = d_d -> 0.2
    assert dyn.column_speed(v_j, 0.7, d_d, t2c, continuous=False) == pytest.approx(0.3)
    assert dyn.column_speed(v_j, 0.5, d_d, t2c, continuous=False) == pytest.approx(0.2)
    # d < d_d: -v_j - (d_d - d)/T2c: d = 0.3 -> -0.2 - 0.1 = -0.3
    assert dyn.column_speed(v_j, 0.3, d_d, t2c, continuous=False) == pytest.approx(-0.3)
    # the jump at d = d_d is 2 v_j = 0.4
    eps = 1e-9
    above = dyn.column_speed(v_j, d_d, d_d, t2c, continuous=False)
    below = dyn.column_speed(v_j, d_d - eps, d_d, t2c, continuous=False)
    assert above - below == pytest.approx(2 * v_j, abs=1e-8)


def test_eq17_continuous_c5() -> None:
    v_j, d_d, t2c = 0.2, 0.5, 2.0
    assert dyn.column_speed(v_j, 0.3, d_d, t2c, continuous=True) == pytest.approx(0.1)  # 0.2 - 0.2/2
    assert dyn.column_speed(v_j, 0.7, d_d, t2c, continuous=True) == pytest.approx(0.3)
    eps = 1e-9
    gap_jump = dyn.column_speed(v_j, d_d, d_d, t2c) - dyn.column_speed(v_j, d_d - eps, d_d, t2c)
    assert gap_jump == pytest.approx(eps / t2c, abs=1e-15)  # continuous: slope 1/T2c
    # the default is the continuous form
    assert dyn.column_speed(v_j, 0.3, d_d, t2c) == pytest.approx(0.1)


def test_clamp() -> None:
    assert dyn.clamp(0.5, 0.0, 0.3) == 0.3
    assert dyn.clamp(-0.1, 0.0, 0.3) == 0.0
    assert dyn.clamp(0.1, 0.0, 0.3) == 0.1
    assert dyn.clamp(-0.2, -0.1, 0.3) == -0.1
    assert dyn.clamp(7.0, 0.2, 0.2) == 0.2


def test_along_track_lag() -> None:
    # a = (p_j - p_i) . h_j
    assert dyn.along_track_lag(0.0, 0.0, 1.0, 1.0, 0.0) == pytest.approx(1.0)
    assert dyn.along_track_lag(0.0, 0.0, 1.0, 1.0, PI / 2) == pytest.approx(1.0)
    assert dyn.along_track_lag(0.0, 0.0, 1.0, 1.0, PI / 4) == pytest.approx(SQRT2)
    assert dyn.along_track_lag(0.0, 0.0, 0.0, 0.7, 0.0) == pytest.approx(0.0)  # abeam
    assert dyn.along_track_lag(0.0, 0.0, -0.3, 0.7, 0.0) == pytest.approx(-0.3)  # leader behind


def test_eq18_line_speed_and_c3() -> None:
    assert dyn.line_speed(0.2, 0.5, 5.0, along_track=False) == 0.2  # eq. 18: v_j
    assert dyn.line_speed(0.2, 0.5, 5.0, along_track=True) == pytest.approx(0.3)  # 0.2 + 0.5/5
    assert dyn.line_speed(0.2, -0.5, 5.0) == pytest.approx(0.1)  # follower ahead slows down
    assert dyn.line_speed(0.2, 0.0, 5.0) == pytest.approx(0.2)


def test_velocity_rate() -> None:
    assert dyn.velocity_rate(0.1, 0.3, 2.0) == pytest.approx(0.4)  # -2 (0.1 - 0.3)
    assert dyn.velocity_rate(0.3, 0.1, 2.0) == pytest.approx(-0.4)
    assert dyn.velocity_rate(0.2, 0.2, 2.0) == 0.0


# --- controller.decide ------------------------------------------------------------

SPEC = SensorSpec(
    zeta=[float(z) for z in np.linspace(-PI / 2, PI / 2, 11)], sector_width=PI / 10, rays_per_sensor=5, range_m=0.8
)
SENSORS = SensorModel(np.asarray(SPEC.zeta, dtype=float), SPEC.sector_width, SPEC.range_m, ray_offsets(SPEC))
FRONT, LEFT1 = 5, 6  # zeta = 0 and zeta = +pi/10
NOTHING = np.full(11, 0.8)  # a reading equal to the range: nothing sensed


def _obs(
    ir: np.ndarray, target: tuple[float, float] | None = None, lead: LeaderState | None = None, v: float = 0.0
) -> Observation:
    return Observation(x=0.0, y=0.0, phi=0.0, v=v, radius=R, ir_m=ir, target=target, leader=lead)


def _decide(obs: Observation, relation: Relation, p: Params | None = None) -> Decision:
    return decide(obs, relation, SENSORS, p if p is not None else Params(), 0.0, 0.0)


def test_decide_team_leader_turns_toward_target_left() -> None:
    # target straight left at 3 m: psi_tar = pi/2, f = -1 * sin(0 - pi/2) = +1 (turn left)
    out = _decide(_obs(NOTHING, target=(0.0, 3.0)), leader(0))
    assert out.regime == "leader"
    assert out.omega == pytest.approx(1.0)
    assert out.omega > 0
    assert out.v_d == pytest.approx(0.2)  # min(v_cruise 0.2, 3/5 = 0.6)
    # v_next = 0 + dt * (-c_v (0 - 0.2)) = 0.05 * 0.4 = 0.02
    assert out.v_next == pytest.approx(0.02)


def test_decide_team_leader_turns_toward_target_right_and_slows_near_it() -> None:
    # target 0.5 m to the right: psi_tar = -pi/2, f = -sin(pi/2) = -1; v_d = min(0.2, 0.5/5) = 0.1
    out = _decide(_obs(NOTHING, target=(0.0, -0.5)), leader(0))
    assert out.omega == pytest.approx(-1.0)
    assert out.v_d == pytest.approx(0.1)
    assert out.v_next == pytest.approx(0.05 * 2.0 * 0.1)


def test_decide_forcelet_from_left_sensor_turns_right() -> None:
    ir = NOTHING.copy()
    ir[LEFT1] = 0.3
    out = _decide(_obs(ir, target=None), leader(0))
    # lambda = beta1 exp(-0.3/0.2), sigma = atan(tan(pi/20) + 0.1/0.4), phi - psi_s = -zeta = -pi/10
    lam = (1 / (3.5 * 0.05)) * math.exp(-1.5)
    sigma = math.atan(0.15838444032453627 + 0.25)
    x = -PI / 10
    expected = lam * x * math.exp(-x * x / (2 * sigma * sigma))
    assert out.f_obstacles == pytest.approx(expected, rel=1e-9)
    assert out.f_obstacles < 0
    assert out.omega == pytest.approx(expected, rel=1e-9)


FAR_SLOW_LEADER = LeaderState(x=2.0, y=0.0, phi=0.0, v=0.05, radius=R)
FAR_LEADER = LeaderState(x=2.0, y=0.0, phi=0.0, v=0.2, radius=R)


@pytest.mark.parametrize("c2", [True, False])
def test_decide_obstacle_ahead_regime_c2_when_cap_binds(c2: bool) -> None:
    # column d = 0.5, leader 1.8 m gap ahead: v_formation = clamp(0.2 + 1.3/2, 0, 0.3) = 0.3
    ir = NOTHING.copy()
    ir[FRONT] = 0.3
    # C10 off: eq. 16's d_min / T_2c,obs exactly (C10's stop gap is tested below)
    out = _decide(_obs(ir, lead=FAR_LEADER), column(1, 0, 0.5), Params(c2_obstacle_speed_cap=c2, c10_safety_gap=False))
    assert out.regime == "obstacle"
    assert out.masked == 0
    assert out.v_d == pytest.approx(0.15)  # min(0.3, 0.3/2) = 0.3/2


def test_decide_obstacle_speed_is_a_cap_c2() -> None:
    # column d = 1.8 to a slow leader at gap 1.8: v_formation = 0.05 - 0/2 = 0.05
    ir = NOTHING.copy()
    ir[FRONT] = 0.3
    on = _decide(_obs(ir, lead=FAR_SLOW_LEADER), column(1, 0, 1.8), Params(c10_safety_gap=False))
    assert on.regime == "obstacle"
    assert on.v_d == pytest.approx(0.05)  # min(0.05, 0.15)
    literal_eq16 = Params(c2_obstacle_speed_cap=False, c10_safety_gap=False)
    off = _decide(_obs(ir, lead=FAR_SLOW_LEADER), column(1, 0, 1.8), literal_eq16)
    assert off.regime == "obstacle"
    assert off.v_d == pytest.approx(0.15)  # literal eq. 16: 0.3/2, larger than v_formation 0.05
    assert off.v_d > on.v_d


def test_decide_literal_eq16_speeds_up_toward_obstacle() -> None:
    ir = NOTHING.copy()
    ir[FRONT] = 0.6
    # sigma = atan(tan(pi/20) + 0.1/0.7) = 0.293 > |zeta| = 0: obstacle regime
    literal_eq16 = Params(c2_obstacle_speed_cap=False, c10_safety_gap=False)
    off = _decide(_obs(ir, lead=FAR_SLOW_LEADER, v=0.05), column(1, 0, 1.8), literal_eq16)
    assert off.regime == "obstacle"
    assert off.v_d == pytest.approx(0.3)  # 0.6/2: faster than the 0.05 the formation wants
    assert off.v_next > 0.05  # accelerates toward the obstacle: 0.05 + 0.05*2*(0.3-0.05)
    assert off.v_next == pytest.approx(0.05 + 0.05 * 2.0 * 0.25)
    on = _decide(_obs(ir, lead=FAR_SLOW_LEADER, v=0.05), column(1, 0, 1.8))
    assert on.v_d == pytest.approx(0.05)
    assert on.v_next == pytest.approx(0.05)


def test_c10_eq16_slows_to_a_stop_between_g_safe_and_g_stop() -> None:
    p = Params()
    ir = NOTHING.copy()

    def v_d(gap: float, params: Params = p) -> float:
        ir[FRONT] = gap
        out = _decide(_obs(ir, lead=FAR_LEADER), column(1, 0, 0.5), params)
        assert out.regime == "obstacle"
        return out.v_d

    assert v_d(0.3) == pytest.approx(0.3 / p.t2c_obs)  # beyond g_safe: eq. 16 unchanged
    middle = (p.safety_gap + p.stop_gap) / 2
    assert v_d(middle) == pytest.approx(middle / p.t2c_obs * 0.5)
    assert v_d(p.stop_gap * 0.5) == 0.0  # nearer than g_stop: stand
    assert v_d(p.stop_gap * 0.5, Params(c10_safety_gap=False)) > 0.0  # eq. 16 creeps on


def test_c10_the_unmasked_gap_grows_with_the_stopping_distance() -> None:
    from agents.dynamics import unmasked_gap

    assert unmasked_gap(0.0, 0.05, 2.0) == 0.05
    assert unmasked_gap(0.2, 0.05, 2.0) == pytest.approx(0.15)  # 0.05 + v / c_v
    assert unmasked_gap(-0.1, 0.05, 2.0) == 0.05


def test_c10_a_leader_nearer_than_g_safe_is_not_masked() -> None:
    near = LeaderState(x=0.2 + 0.03, y=0.0, phi=0.0, v=0.2, radius=R)  # 0.03 m ahead, inside g_safe
    ir = np.minimum(predicted_disc_readings(0.0, 0.0, 0.0, R, SENSORS.offsets, near.x, near.y, R), 0.8)
    on = _decide(_obs(ir, lead=near), column(1, 0, 0.5), Params())
    off = _decide(_obs(ir, lead=near), column(1, 0, 0.5), Params(c10_safety_gap=False))
    assert off.masked > 0 and off.regime == "formation"  # C1 alone hides the leader it is about to hit
    assert on.masked < off.masked and on.regime == "obstacle" and on.v_d == 0.0


def _leader_ahead_readings() -> tuple[LeaderState, np.ndarray]:
    lead = LeaderState(x=0.7, y=0.0, phi=0.0, v=0.2, radius=R)  # 0.5 m gap straight ahead
    predicted = predicted_disc_readings(0.0, 0.0, 0.0, R, SENSORS.offsets, lead.x, lead.y, lead.radius)
    ir = np.minimum(predicted, 0.8)
    # hand check: the front sensor's centre ray hits the leader's surface 0.5 m from ours
    assert ir[FRONT] == pytest.approx(0.5, abs=1e-12)
    return lead, ir


def test_decide_c1_leader_masking_on() -> None:
    lead, ir = _leader_ahead_readings()
    out = _decide(_obs(ir, lead=lead, v=0.2), column(1, 0, 0.5))
    assert out.regime == "formation"
    assert out.masked == int(np.sum(ir < 0.8)) >= 1
    assert out.f_obstacles == 0.0
    assert out.v_d == pytest.approx(0.2)  # v_j - (0.5 - 0.5)/2


def test_decide_c1_leader_masking_off() -> None:
    lead, ir = _leader_ahead_readings()
    out = _decide(_obs(ir, lead=lead, v=0.2), column(1, 0, 0.5), Params(c1_leader_masking=False))
    assert out.regime == "obstacle"
    assert out.masked == 0


def test_decide_line_follower_keeps_leader_returns() -> None:
    # a line leader abeam on the left at 0.5 m gap: its return is kept (C1 is column/oblique only)
    lead = LeaderState(x=0.0, y=0.7, phi=0.0, v=0.2, radius=R)
    ir = np.minimum(predicted_disc_readings(0.0, 0.0, 0.0, R, SENSORS.offsets, 0.0, 0.7, R), 0.8)
    assert ir[10] == pytest.approx(0.5, abs=1e-12)  # zeta = +pi/2
    out = _decide(_obs(ir, lead=lead, v=0.2), line(1, 0, 0.5, 1))
    assert out.masked == 0
    assert out.f_obstacles < 0  # pushed to the right, away from the leader
    assert out.regime == "formation"  # |zeta| = pi/2 is outside sigma_s


# --- parameter validation -----------------------------------------------------------


def test_params_reject_non_positive_and_nan_rates() -> None:
    with pytest.raises(ValueError, match="dt"):
        Params(dt=0.0)
    with pytest.raises(ValueError, match="dt"):
        Params(dt=math.nan)  # `not nan > 0` is True: rejected
    with pytest.raises(ValueError, match="q_heading"):
        Params(q_heading=-0.1)


@pytest.mark.parametrize("name", ["q_heading", "q_velocity", "beta1", "lambda_tar", "v_cruise", "arrive_radius"])
def test_params_reject_nan(name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Params(**{name: math.nan})  # type: ignore[arg-type]
