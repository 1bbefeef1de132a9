r"""Mohr–Coulomb.

.. math::

    F = \frac{3}{3-\sin\varphi}\Big[(\sigma_1-\sigma_3) - (\sigma_1+\sigma_3)\sin\varphi
        - 2c\cos\varphi\Big]
      = \frac{3}{3-\sin\varphi}\Big[(\tilde\sigma_1-\tilde\sigma_3)
        - (\tilde\sigma_1+\tilde\sigma_3)\sin\varphi\Big],
    \qquad \tilde\sigma = \sigma + c\cot\varphi,

with sorted principal stresses (compression positive). The factor makes F = q − M_c p̃ on the
compression meridian (see :mod:`criteria.base`). Closed forms: M_c = 6 sin φ/(3 − sin φ),
M_e = 6 sin φ/(3 + sin φ).

Gradient: piecewise constant, :math:`\tfrac{3}{3-\sin\varphi}(1-\sin\varphi,\,0,\,-(1+\sin\varphi))`
on (σ1, σ2, σ3). On an edge (two equal principal stresses) the face is the one a stable sort picks
(of two equal stresses the one earlier in the input is taken as the larger). Hessian: zero.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from criteria.base import (Criterion, check_range, descending_order, mohr_coulomb_radius_ratio, mohr_coulomb_sin_phi,
                           scatter_sorted)
from criteria.invariants import _principal

# The section functions of MC live in criteria.base, whose Criterion.friction_angle needs them;
# they are part of this module's interface too.
__all__ = ["MohrCoulomb", "mohr_coulomb_radius_ratio", "mohr_coulomb_sin_phi"]


@dataclass(frozen=True, kw_only=True)
class MohrCoulomb(Criterion):
    """Mohr–Coulomb criterion.

    Parameters
    ----------
    phi_deg : float
        Friction angle, deg, in (0, 90).
    c : float
        Cohesion, Pa, ≥ 0.
    """

    phi_deg: float  #: deg, friction angle
    c: float = 0.0  #: Pa, cohesion

    name = "MC"
    units = {"phi_deg": "deg", "c": "Pa"}
    n_params = 1

    def __post_init__(self):
        object.__setattr__(self, "phi_deg", check_range("MC", "phi_deg", self.phi_deg, 0.0, 90.0,
                                                        lo_open=True, hi_open=True, unit="deg"))
        object.__setattr__(self, "c", check_range("MC", "c", self.c, 0.0, unit="Pa"))

    @property
    def sin_phi(self) -> float:
        return math.sin(math.radians(self.phi_deg))

    @property
    def attraction(self) -> float:
        return self.c / math.tan(math.radians(self.phi_deg))

    def radius_ratio(self, theta_deg):
        return mohr_coulomb_radius_ratio(self.sin_phi, theta_deg)

    def section_corners(self) -> tuple[float, ...]:
        """Lode angles (deg) of the section's corners in [−30°, 30°]: the two meridians."""
        return (-30.0, 30.0)

    def _scale(self) -> float:
        return 3.0 / (3.0 - self.sin_phi)

    def yield_function(self, s):
        t = -np.sort(-_principal(s), axis=-1) + self.attraction
        sp = self.sin_phi
        return self._scale() * ((t[..., 0] - t[..., 2]) - (t[..., 0] + t[..., 2]) * sp)

    def gradient(self, s):
        s = _principal(s)
        sp = self.sin_phi
        g = self._scale() * np.array([1.0 - sp, 0.0, -(1.0 + sp)])
        return scatter_sorted(np.broadcast_to(g, s.shape).copy(), descending_order(s))

    def hessian(self, s):
        s = _principal(s)
        return np.zeros(s.shape + (3,))
