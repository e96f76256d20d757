"""The heading field of one decision sampled over phi: what Fig. 7 plots.

phi-dot(phi) = sum of force-lets (eq. 10-11) + the formation or target
attractors (eqs. 1-9), each -strength * sin(phi - direction).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from agents.controller import Decision
from agents.dynamics import forcelet_field

FloatArray = NDArray[np.float64]


def phi_grid(samples: int) -> FloatArray:
    """``samples`` headings evenly over [-pi, pi)."""
    result: FloatArray = -np.pi + 2 * np.pi * np.arange(samples) / samples
    return result


def heading_field(decision: Decision, phi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(obstacle contribution, formation contribution) of phi-dot at each heading in ``phi``."""
    if decision.forcelets:
        psi_s, lambda_s, sigma_s = np.array(decision.forcelets).T
        f_obstacles = forcelet_field(phi, psi_s, lambda_s, sigma_s)
    else:
        f_obstacles = np.zeros_like(phi)
    # sum_k -a_k sin(phi - psi_k) = -(X sin(phi) - Y cos(phi)), X = sum a cos psi, Y = sum a sin psi
    x = sum(a * math.cos(psi) for a, psi in decision.attractors)
    y = sum(a * math.sin(psi) for a, psi in decision.attractors)
    f_formation: FloatArray = y * np.cos(phi) - x * np.sin(phi)
    return f_obstacles, f_formation
