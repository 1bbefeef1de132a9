r"""Yu's unified strength theory (UST), the reference's two-branch form with two friction ratios.

With sorted shifted stresses :math:`\tilde\sigma_1 \ge \tilde\sigma_2 \ge \tilde\sigma_3`,

.. math::

    F_1 = \tilde\sigma_1 - \frac{\alpha_1}{1+B}\,(B\tilde\sigma_2 + \tilde\sigma_3), \qquad
    F_2 = \frac{\tilde\sigma_1 + B\tilde\sigma_2}{1+B} - \alpha_2\tilde\sigma_3,

    F = \frac{3}{\alpha_1 + 2}\,\max(F_1, F_2),

α1 = (1 + sin φ_c)/(1 − sin φ_c) from compression, α2 likewise from extension, B ∈ [0, 1]
(B = 0: Mohr–Coulomb; B = 1: twin-shear). The factor 3/(α1 + 2) gives F = q − M_c p̃ on the
compression meridian.

Why max, not Yu's switch: Yu selects F1 when σ2 ≤ (σ1 + α σ3)/(1 + α). That rule makes the
branches meet only when α1 = α2; with α1 ≠ α2 it leaves a step in the surface. Taking the
larger branch switches exactly where F1 = F2, so the surface is continuous for any α1, α2.

Meaning of the parameters: the compression strength is σ1/σ3 = α1 only if F2 ≤ 0 there, and the
extension strength is α2 only if F1 ≤ 0 there. Both conditions are lower bounds on B,

.. math:: B \ge B_{min} = \max\Big(0,\ \frac{\alpha_1-\alpha_2}{\alpha_2-1},\
          \frac{\alpha_2-\alpha_1}{\alpha_2(\alpha_1-1)}\Big),

which the constructor enforces (so B = 0 requires α1 = α2, as MC has one angle).

Cohesion: the surface is shifted by a = c cot φ_c with sin φ_c = (α1 − 1)/(α1 + 1), so that it
matches MC(φ_c, c) in compression.

Gradient: that of the active branch (F1 where F1 ≥ F2), constant on each branch; on an edge of
the sorted order, as in :mod:`criteria.mohr_coulomb`. Hessian: zero.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from criteria.base import Criterion, canonical_lode_angle, check_range, descending_order, scatter_sorted
from criteria.errors import CriterionParameterError
from criteria.invariants import _principal, deviatoric_direction


def ust_B_min(alpha1: float, alpha2: float) -> float:
    """Smallest B for which α1 is the compression and α2 the extension strength ratio."""
    return max(0.0, (alpha1 - alpha2) / (alpha2 - 1.0), (alpha2 - alpha1) / (alpha2 * (alpha1 - 1.0)))


def alpha_from_phi(phi_deg) -> np.ndarray:
    """α = (1 + sin φ)/(1 − sin φ), the principal stress ratio σ1/σ3 at MC failure."""
    s = np.sin(np.radians(phi_deg))
    return (1.0 + s) / (1.0 - s)


@dataclass(frozen=True, kw_only=True)
class UnifiedStrength(Criterion):
    """Unified strength theory with compression and extension friction ratios.

    Parameters
    ----------
    alpha1 : float
        σ1/σ3 at failure in triaxial compression, > 1.
    alpha2 : float
        σ1/σ3 at failure in triaxial extension, > 1.
    B : float
        Weight of the intermediate principal stress, in [B_min(α1, α2), 1] (see module docstring).
    c : float
        Cohesion (MC cohesion in compression), Pa, ≥ 0.
    """

    alpha1: float  #: -, σ1/σ3 at failure in compression
    alpha2: float  #: -, σ1/σ3 at failure in extension
    B: float  #: -, intermediate principal stress weight
    c: float = 0.0  #: Pa, cohesion in compression

    name = "UST"
    units = {"alpha1": "1", "alpha2": "1", "B": "1", "c": "Pa"}
    n_params = 3

    def __post_init__(self):
        for key in ("alpha1", "alpha2"):
            object.__setattr__(self, key, check_range("UST", key, getattr(self, key), 1.0, lo_open=True))
        object.__setattr__(self, "B", check_range("UST", "B", self.B, 0.0, 1.0))
        object.__setattr__(self, "c", check_range("UST", "c", self.c, 0.0, unit="Pa"))
        b_min = ust_B_min(self.alpha1, self.alpha2)
        if self.B < b_min - 1e-12:
            raise CriterionParameterError(
                "UST", "B", f"must be in [{b_min:.6g}, 1] for alpha1={self.alpha1:g}, alpha2={self.alpha2:g} "
                f"(below it the other branch cuts off the {'compression' if self.alpha2 < self.alpha1 else 'extension'}"
                f" corner, so alpha1/alpha2 would not be the strength ratios), got {self.B!r}")

    @property
    def attraction(self) -> float:
        return self.c * 2.0 * math.sqrt(self.alpha1) / (self.alpha1 - 1.0)

    def _coefficients(self):
        a1, a2, B = self.alpha1, self.alpha2, self.B
        c1 = np.array([1.0, -a1 * B / (1.0 + B), -a1 / (1.0 + B)])
        c2 = np.array([1.0 / (1.0 + B), B / (1.0 + B), -a2])
        return c1, c2, 3.0 / (a1 + 2.0)

    def branches(self, s):
        """(F1, F2), each (...), Pa, unscaled branch values at principal stresses ``s`` (any order)."""
        t = -np.sort(-_principal(s), axis=-1) + self.attraction
        c1, c2, _ = self._coefficients()
        return t @ c1, t @ c2

    def yield_function(self, s):
        f1, f2 = self.branches(s)
        return self._coefficients()[2] * np.maximum(f1, f2)

    def gradient(self, s):
        s = _principal(s)
        f1, f2 = self.branches(s)
        c1, c2, k = self._coefficients()
        g = k * np.where((f1 >= f2)[..., None], c1, c2)
        return scatter_sorted(g, descending_order(s))

    def hessian(self, s):
        return np.zeros(_principal(s).shape + (3,))

    def radius_ratio(self, theta_deg):
        # each branch is linear along a ray of the deviatoric plane: F_i(p̃1 + r c) = p̃ F_i(1) + r F_i(c)
        c = deviatoric_direction(canonical_lode_angle(theta_deg))
        c1, c2, _ = self._coefficients()
        rho1 = -c1.sum() / (c @ c1)
        rho2 = -c2.sum() / (c @ c2)
        return np.minimum(rho1, rho2)

    def section_corners(self) -> tuple[float, ...]:
        """Lode angles (deg) of the corners of the deviatoric section in [−30°, 30°], in order.

        The section is straight between them: the compression and extension meridians and, for
        B > 0 with the two branches distinct, the interior kink where F1 = F2 (∂F/∂σ2 changes sign
        there, which is where a plane-strain limit state sits).
        """
        c1, c2, _ = self._coefficients()
        d = c1 / (self.alpha1 - 1.0) - c2 / (self.alpha2 - 1.0)  # (c_i/k_i)·e(θ) equal at the kink
        # d·e(θ) ∝ cos a (d0 − (d1 + d2)/2) + sin a (√3/2)(d1 − d2), a = θ + 30°
        x, y = d[0] - 0.5 * (d[1] + d[2]), 0.5 * math.sqrt(3.0) * (d[1] - d[2])
        if math.hypot(x, y) <= 1e-12 * np.abs(d).sum() + 1e-300:
            return (-30.0, 30.0)
        theta = math.degrees(math.atan2(-x, y)) - 30.0
        theta = (theta + 90.0) % 180.0 - 90.0  # the root modulo 180°
        return (-30.0, theta, 30.0) if -30.0 + 1e-9 < theta < 30.0 - 1e-9 else (-30.0, 30.0)

    def yu_switch_branch(self, s):
        """Yu's original σ2 rule: True where it selects F1 (σ̃2 ≤ (σ̃1 + α1 σ̃3)/(1 + α1)).

        Kept to show the trap it sets when α1 ≠ α2 (tested: the surface it implies has a step).
        """
        t = -np.sort(-_principal(s), axis=-1) + self.attraction
        return t[..., 1] <= (t[..., 0] + self.alpha1 * t[..., 2]) / (1.0 + self.alpha1)
