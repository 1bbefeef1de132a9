r"""Verification of the footing model against closed-form bearing capacities.

Contract
--------
``run_cases(level)`` runs every case of :data:`CASES` at mesh level ``level`` and returns one dict
per case: ``name, computed, closed_form, rel_error, tolerance, passed, limit_reached, elements,
dofs, newton_iterations, seconds`` (computed and closed form in Pa). The pipeline's
``--verify`` writes the list as ``verification.json``.

Cases (associated flow, plane strain, E = 30 MPa, ν = 0.3, B = 2 m)
--------------------------------------------------------------------
* ``tresca``: φ = 0, c = 10 kPa, weightless, smooth: Prandtl, :math:`q_u = (2+\pi)\,c`; 2 %.
* ``mohr_coulomb_phi20`` / ``_phi30``: c = 10 kPa, weightless, smooth: Prandtl–Reissner,
  :math:`q_u = c N_c`, :math:`N_c = (N_q - 1)\cot\varphi`,
  :math:`N_q = e^{\pi\tan\varphi}\tan^2(\pi/4+\varphi/2)`; 3 %.
* ``surcharge_phi30``: c = 0, q0 = 10 kPa, weightless, smooth: :math:`q_u = q_0 N_q`; 5 %.
* Lode-dependent surfaces with their own return mapping (weightless, smooth): UST with B = 0 and
  α1 = α2 = N_φ (Mohr-Coulomb) for c·N_c (3 %) and q0·N_q (5 %); VE with β = 0 (a cone) at the
  plane-strain Drucker-Prager match of φ = 30° for q0·N_q (5 %); the seed study's VE shape and a
  UST (α1 = 3, α2 = 3.54, B = 0.5), Lade-Duncan and Matsuoka-Nakai (φ = 30° in compression),
  each with q0 = 20 kPa, for q0·N_q(φ_ps), φ_ps the surface's plane-strain angle (3 %).
* ``self_weight_phi30_rough``: c = 0, q0 = 0, γ = 18 kN/m³, rough:
  :math:`q_u = \tfrac12\gamma B N_\gamma` with the exact :math:`N_\gamma = 14.75` of Martin
  (2005) for a rough footing and φ = 30° (recalled, not checked against the paper's table); 5 %.

Why N_γ is the hardest: the displacement FE overestimates every collapse load (the discrete
mechanism is stiffer than the true one, an upper-bound-like error of a few per cent at these
mesh sizes), and for N_γ the collapse is governed by the stress-free soil at the surface next to
the footing edge, where the cohesionless material sits at the apex of its cone and the
mechanism is poorly resolved by a mesh graded only toward the edge. The load also keeps creeping
up on the "plateau" because the dilatant associated flow makes the mechanism lift the surface.
The difference to Martin's value is therefore expected positive and to shrink with the level.

References
----------
Prandtl (1920); Reissner (1924); C.M. Martin (2005), "Exact bearing capacity calculations using
the method of characteristics", Proc. 11th IACMAG, Turin, vol. 4, 441–450.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from criteria.base import canonical_lode_angle
from fem.limit import limit_load, prandtl_nc, prandtl_nq
from fem.material import SoilModel
from fem.plane_strain import Elasticity

#: Martin (2005), exact N_γ of a rough strip footing on cohesionless soil without surcharge, φ = 30°.
N_GAMMA_ROUGH_PHI30_MARTIN = 14.75


class Tresca:
    """Tresca yield surface (the φ = 0 limit of Mohr–Coulomb), in the interface of ``criteria``.

    ``criteria.MohrCoulomb`` accepts only φ > 0 (its surface is a cone with apex c·cot φ); the
    Prandtl case needs the cylinder. F = σ1 − σ3 − 2c (Pa), compression positive, any order.
    """

    name = "Tresca"

    def __init__(self, *, c: float):
        if not (math.isfinite(c) and c > 0):
            raise ValueError(f"c: Tresca needs a positive cohesion in Pa, got {c!r}")
        self.c = float(c)

    #: a cylinder: no apex, no tensile limit (the apex shift of the stage is zero for it)
    attraction = math.inf

    def yield_function(self, s):
        s = np.asarray(s, dtype=float)
        return s.max(axis=-1) - s.min(axis=-1) - 2.0 * self.c

    def gradient(self, s):
        s = np.asarray(s, dtype=float)
        order = np.argsort(-s, axis=-1, kind="stable")
        g = np.zeros_like(s)
        np.put_along_axis(g, order[..., :1], 1.0, axis=-1)
        np.put_along_axis(g, order[..., 2:], -1.0, axis=-1)
        return g

    def hessian(self, s):
        return np.zeros(np.shape(s) + (3,))

    def radius(self, p, theta_deg):
        # σ1 − σ3 = r √(2/3) (cos a − cos(a + 120°)) with a = θ + 30° on the sorted deviator.
        a = np.radians(canonical_lode_angle(theta_deg) + 30.0)
        spread = math.sqrt(2.0 / 3.0) * (np.cos(a) - np.cos(a + 2.0 * math.pi / 3.0))
        return 2.0 * self.c / spread + 0.0 * np.asarray(p, dtype=float)


@dataclass(frozen=True)
class Case:
    name: str
    phi_deg: float
    c: float  #: Pa
    surcharge: float  #: Pa
    gamma: float  #: N/m³
    rough: bool
    closed_form: float  #: Pa
    tolerance: float  #: relative
    make: Callable | None = None  #: builds the criterion; None = Tresca (φ = 0) or Mohr-Coulomb(φ, c)
    #: run the plane-strain Mohr-Coulomb cross-check beside the own run (the general Lode-dependent
    #: cases; a UST with B = 0, α1 = α2 is Mohr-Coulomb itself, which the MC cases already check)
    cross_check: bool = False


WIDTH = 2.0  #: m
ELASTIC = Elasticity(young=30e6, poisson=0.3)
_C, _Q0, _GAMMA = 10e3, 10e3, 18e3

def _ust_mc(phi_deg: float, c: float = 0.0):
    from criteria import UnifiedStrength
    from criteria.unified_strength import alpha_from_phi

    a = float(alpha_from_phi(phi_deg))
    return UnifiedStrength(alpha1=a, alpha2=a, B=0.0, c=c)


def _ve_cone(phi_deg: float):
    """VE with β = 0 (a cone) at the plane-strain Drucker-Prager match of φ."""
    from criteria import DruckerPrager, VanEekelen

    dp = DruckerPrager.matched(phi_deg=phi_deg, variant="plane_strain")
    return VanEekelen(alpha=float(dp.radius_ratio(0.0)), beta=0.0, n=-0.229)


def _ve_seed_shape():
    """The seed study's VE shape (β = −0.85, n = −0.123) scaled to φ = 30° in compression."""
    from criteria import VanEekelen

    rho_c = math.sqrt(2.0 / 3.0) * 6.0 * 0.5 / 2.5  # r/p of MC φ = 30° in compression
    return VanEekelen(alpha=rho_c / 0.15 ** -0.123, beta=-0.85, n=-0.123)


def _lade_duncan():
    from criteria import LadeDuncan

    return LadeDuncan(phi_deg=30.0)


def _matsuoka_nakai():
    from criteria import MatsuokaNakai

    return MatsuokaNakai(phi_deg=30.0)


def _ust_general():
    from criteria import UnifiedStrength

    return UnifiedStrength(alpha1=3.0, alpha2=3.54, B=0.5)


def _phi_ps(make) -> float:
    from fem.equivalent import plane_strain_friction_angle

    return plane_strain_friction_angle(make())[0]


CASES = (
    Case("tresca", 0.0, _C, 0.0, 0.0, False, (2.0 + math.pi) * _C, 0.02),
    Case("mohr_coulomb_phi20", 20.0, _C, 0.0, 0.0, False, _C * prandtl_nc(20.0), 0.03),
    Case("mohr_coulomb_phi30", 30.0, _C, 0.0, 0.0, False, _C * prandtl_nc(30.0), 0.03),
    Case("surcharge_phi30", 30.0, 0.0, _Q0, 0.0, False, _Q0 * prandtl_nq(30.0), 0.05),
    Case("self_weight_phi30_rough", 30.0, 0.0, 0.0, _GAMMA, True,
         0.5 * _GAMMA * WIDTH * N_GAMMA_ROUGH_PHI30_MARTIN, 0.05),
    # Lode-dependent surfaces, each with its own return mapping
    Case("ust_b0_cohesion_phi30", 30.0, _C, 0.0, 0.0, False, _C * prandtl_nc(30.0), 0.03,
         lambda: _ust_mc(30.0, _C)),
    Case("ust_b0_surcharge_phi30", 30.0, 0.0, _Q0, 0.0, False, _Q0 * prandtl_nq(30.0), 0.05, lambda: _ust_mc(30.0)),
    Case("ve_beta0_surcharge_phi30", 30.0, 0.0, _Q0, 0.0, False, _Q0 * prandtl_nq(30.0), 0.05,
         lambda: _ve_cone(30.0)),
    Case("ve_seed_shape_surcharge", 30.0, 0.0, 2 * _Q0, 0.0, False, 2 * _Q0 * prandtl_nq(_phi_ps(_ve_seed_shape)),
         0.03, _ve_seed_shape, cross_check=True),
    Case("ust_general_surcharge", 30.0, 0.0, 2 * _Q0, 0.0, False, 2 * _Q0 * prandtl_nq(_phi_ps(_ust_general)),
         0.03, _ust_general, cross_check=True),
    Case("lade_duncan_surcharge", 30.0, 0.0, 2 * _Q0, 0.0, False, 2 * _Q0 * prandtl_nq(_phi_ps(_lade_duncan)),
         0.03, _lade_duncan, cross_check=True),
    Case("matsuoka_nakai_surcharge", 30.0, 0.0, 2 * _Q0, 0.0, False,
         2 * _Q0 * prandtl_nq(_phi_ps(_matsuoka_nakai)), 0.03, _matsuoka_nakai, cross_check=True),
)


def case_criterion(case: Case):
    """The yield surface of a case: its own, else Tresca for φ = 0 and ``criteria.MohrCoulomb`` otherwise."""
    if case.make is not None:
        return case.make()
    if case.phi_deg == 0:
        return Tresca(c=case.c)
    from criteria import MohrCoulomb
    return MohrCoulomb(phi_deg=case.phi_deg, c=case.c)


def run_case(case: Case, level: int) -> dict:
    """Run one case; see the module docstring for the keys."""
    t0 = time.perf_counter()
    from fem.mesh import footing_mesh

    K0 = 1.0 - math.sin(math.radians(case.phi_deg))
    surface = case_criterion(case)
    extent = max(case.phi_deg, _phi_ps(lambda: surface)) if case.make is not None else case.phi_deg
    h_edge = footing_mesh(WIDTH, level, None, phi_deg=extent).h_edge
    # The stage's own path: the apex shift of the stress-free surface and its correction apply to
    # the self-weight case (γ > 0, q0 = c = 0) and vanish for the others.
    result, limit = limit_load(surface, ELASTIC, None, h_edge, cross_check=case.cross_check, width=WIDTH, gamma=case.gamma,
                               surcharge=case.surcharge, rough=case.rough, K0=K0, mesh_level=level,
                               extent_phi_deg=extent, max_settlement=0.5)
    rel = limit.bearing_capacity / case.closed_form - 1.0
    return {
        "name": case.name, "computed": limit.bearing_capacity, "closed_form": case.closed_form,
        "apex_shift": limit.apex_shift, "shift_correction": limit.shift_correction,
        "termination": limit.reason, "equivalent_capacity": limit.equivalent_capacity,
        "rel_error": rel, "tolerance": case.tolerance, "passed": bool(abs(rel) <= case.tolerance),
        "limit_reached": bool(result.limit_reached), "elements": int(result.elements), "dofs": int(result.dofs),
        "newton_iterations": int(result.total_iterations), "increments": int(result.newton_iterations.size),
        "step_cuts": result.cuts, "mesh_level": level, "seconds": time.perf_counter() - t0,
    }


def run_cases(level: int = 2, names: tuple[str, ...] | None = None) -> list[dict]:
    """Run the verification cases (all, or those named) at mesh level ``level``."""
    known = {c.name for c in CASES}
    if names is not None and set(names) - known:
        raise ValueError(f"verification case(s) {sorted(set(names) - known)} unknown; known: {sorted(known)}")
    return [run_case(c, level) for c in CASES if names is None or c.name in names]
