"""The bearing capacity of one criterion: its own footing run to collapse, and a cross-check.

Contract
--------
``limit_load(surface, elasticity, dilatancy_deg, h_edge, **footing_kw) -> (FootingResult, LimitLoad)``
runs the footing of :func:`fem.footing.analyse_footing` on ``surface`` itself (its own return
mapping) and, unless ``cross_check=False``, on the plane-strain Mohr-Coulomb equivalent of the
surface. The bearing capacity is the plateau of the own curve; a run that ends without one gives
NaN and the reason (``LimitLoad.reason``). The equivalent's capacity is only ever a second column.

What the own run analyses
-------------------------
* **Apex shift** (:func:`apex_shift`): beside the footing the ground surface carries no stress, so
  a cohesionless cone would hold those points at its apex. A tensile strength ``a = 2γ·h_edge − q0 −
  attraction`` (≥ 0; the weight of two edge elements, vanishing with the mesh) is added, and removed
  again by Caquot's corresponding states: the shifted soil carries the pressure of the plain soil
  under a surcharge a, less a, so ``a·(dq_u/dq0 − 1)`` is subtracted (:func:`shift_correction`).
* **Hyperbolic apex** under associated flow, rounding ``δ = ROUNDING·a``, or without a shift
  ``ROUNDING_UNSHIFTED·(q0 + attraction)``: :class:`fem.equivalent.Rounded` for every surface with a
  smooth deviatoric section (DP, VE, LD, MN and their Davis equivalents), smooth everywhere, its
  return one Newton iteration on one face; :class:`fem.equivalent.RoundedPyramid` for a UST with
  its kink inside the sector (B > 0), whose section corners stay sharp (the return in
  :func:`fem.return_map._pyramid_closest_point`). With the sharp apex the few points next to the
  footing edge that reach it have zero stiffness and the global Newton stalls on them
  (fem/README.md, "Why the Lode-dependent surfaces stalled"). The rounded surface lies between the
  cones shifted by ``a − δ`` and ``a``, so its effect on q_u is at most ``δ·(N_q − 1)``; the
  measured effect is in the README.
* Mohr-Coulomb (and a UST with B = 0) keeps its corners and apex (multi-surface return of
  :mod:`fem.return_map`).

The cross-check: at a plane-strain limit state with no out-of-plane plastic strain every
isotropic criterion acts in the (σ1, σ3) plane as Mohr-Coulomb with its plane-strain friction
angle (:func:`fem.equivalent.plane_strain_friction_angle`), so for associated flow the own and
equivalent capacities must agree to the discretisation error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from fem.equivalent import Rounded, RoundedPyramid, Scaled, Shifted, plane_strain_friction_angle
from fem.return_map import section_corners
from fem.footing import FootingResult, analyse_footing
from fem.material import SoilModel
from fem.plane_strain import Elasticity

#: Hyperbolic rounding of a smooth cone's apex as a fraction of the apex shift.
ROUNDING = 0.5
#: ... and, where a surcharge or cohesion keeps the ground off the apex (no shift), as a fraction of
#: the least isotropic stress of the ground surface, q0 + attraction: the return is then still the
#: smooth one-face return, and q_u moves by at most this fraction of q0·N_q.
ROUNDING_UNSHIFTED = 1e-3


def prandtl_nq(phi_deg: float) -> float:
    """N_q = e^{π tan φ} tan²(45° + φ/2)."""
    phi = math.radians(phi_deg)
    return math.exp(math.pi * math.tan(phi)) * math.tan(math.pi / 4 + phi / 2) ** 2


def prandtl_nc(phi_deg: float) -> float:
    """N_c = (N_q − 1) cot φ, with the limit 2 + π at φ = 0."""
    if phi_deg == 0:
        return 2.0 + math.pi
    return (prandtl_nq(phi_deg) - 1.0) / math.tan(math.radians(phi_deg))


#: edge elements whose weight sets the apex shift (see :func:`apex_shift`)
APEX_SHIFT_ELEMENTS = 2.0


def apex_shift(gamma: float, h_edge: float, surcharge: float, attraction: float) -> float:
    """Tensile strength (Pa) that keeps the ground surface off the apex: ``2γ·h_edge`` less what q0 and c give.

    The least isotropic stress of the ground surface beside the footing is ``q0 + a`` (a the
    criterion's attraction); below the weight of the soil over the two edge elements next to the
    surface — the stress level the mesh can resolve there — the surface soil is raised to it.
    Vanishes with the mesh. One element's weight was too little for the sharp apex of
    Mohr–Coulomb: with the finer edge of the N_γ mesh its own run stalled at s/B = 0.05 % in the
    quick preset (level 0, K0 = 0.536), and reached its plateau with two; the correction
    a·(R − 1) of :func:`shift_correction` removes the shift to first order (N_γ at level 2:
    +4.24 % with one element, +4.46 % with two).
    """
    return max(APEX_SHIFT_ELEMENTS * gamma * h_edge - surcharge - attraction, 0.0)


def smooth_section(surface) -> bool:
    """The surface's deviatoric section is smooth (a ``criteria`` cone: DP, VE, LD, MN), scaled or not."""
    from criteria.conical import ConicalCriterion

    while isinstance(surface, (Scaled, Shifted)):
        surface = surface.base
    return isinstance(surface, ConicalCriterion)


def lode_dependent(surface) -> bool:
    """Neither Mohr-Coulomb nor a circle (DP, Tresca): its plane-strain equivalent is a different surface."""
    import numpy as np
    from criteria import MohrCoulomb

    if isinstance(surface, MohrCoulomb) or not math.isfinite(surface.attraction):
        return False
    ratio = np.asarray(surface.radius_ratio(np.linspace(-30.0, 30.0, 13)), dtype=float)
    return bool(np.ptp(ratio) > 1e-9 * ratio.mean())


def plane_strain_equivalent(surface, dilatancy_deg):
    """Mohr-Coulomb with the surface's plane-strain friction angle (and its cohesion at that angle)."""
    from criteria import MohrCoulomb

    phi_ps, _ = plane_strain_friction_angle(surface, dilatancy_deg)
    return MohrCoulomb(phi_deg=phi_ps, c=surface.attraction * math.tan(math.radians(phi_ps)))


def kinked_section(surface) -> bool:
    """The section is a polygon with a corner inside the sector (a UST with B > 0), scaled or not."""
    corners = section_corners(surface)
    return corners is not None and len(corners) > 2


def apex_rounding(surface, shift: float, surcharge: float, dilatancy_deg: float | None) -> float:
    """δ (Pa) of the hyperbolic apex of the own run's surface; 0 = sharp apex (Mohr-Coulomb,
    a Drucker-Prager potential, or nothing to set its size: weightless, no surcharge, no cohesion)."""
    if dilatancy_deg is not None or not (smooth_section(surface) or kinked_section(surface)):
        return 0.0
    if shift > 0.0:
        return ROUNDING * shift
    attraction = surface.attraction if math.isfinite(surface.attraction) else 0.0
    return ROUNDING_UNSHIFTED * (surcharge + attraction)


def analysed_surface(surface, shift: float, rounding: float):
    """The surface the own run analyses: apex shift, and a hyperbolic apex of size ``rounding``."""
    analysed = Shifted(surface, shift) if shift > 0.0 else surface
    if rounding <= 0.0:
        return analysed
    return Rounded(analysed, rounding) if smooth_section(surface) else RoundedPyramid(analysed, rounding)


@dataclass(frozen=True)
class LimitLoad:
    """The bearing capacity of one criterion run (see :func:`limit_load`)."""

    bearing_capacity: float  #: Pa, from the own plateau; NaN when the own run reached none
    reason: str  #: "plateau", or why the own run ended without one
    plane_strain_friction_angle: float  #: deg, of the analysed surface under its flow rule
    apex_shift: float  #: Pa, tensile strength added to the analysed surface
    rounding: float  #: Pa, hyperbolic apex δ of the analysed surface (0 = sharp apex)
    shift_correction: float  #: Pa, subtracted: apex_shift·(N_q(φ_ps) − 1)
    equivalent_capacity: float = math.nan  #: Pa, the plane-strain Mohr-Coulomb cross-check (NaN: not run or no plateau)
    equivalent: FootingResult | None = None  #: that run


def run(kind: str, surface, elasticity: Elasticity, dilatancy_deg: float | None, h_edge: float,
        **footing_kw) -> FootingResult:
    """One footing run: ``kind`` "own" (the surface) or "equivalent" (its plane-strain Mohr-Coulomb)."""
    surcharge = footing_kw.get("surcharge", 0.0)
    shift = apex_shift(footing_kw.get("gamma", 0.0), h_edge, surcharge, surface.attraction)
    base = plane_strain_equivalent(surface, dilatancy_deg) if kind == "equivalent" else surface
    analysed = analysed_surface(base, shift, apex_rounding(base, shift, surcharge, dilatancy_deg))
    return analyse_footing(SoilModel(criterion=analysed, elasticity=elasticity, dilatancy_deg=dilatancy_deg),
                           **footing_kw)


def shift_correction(shift: float, result: FootingResult, phi_ps: float, dilatancy_deg: float | None) -> float:
    """Pa to subtract from the shifted run's limit pressure: ``a·(dq_u/dq0 − 1)``, to first order in a.

    By Caquot's corresponding states the shifted soil carries q_plain(q0 = a) − a. Under
    associated flow dq_u/dq0 is the run's own surcharge sensitivity (the heave of its collapse
    mechanism, :attr:`fem.footing.FootingResult.surcharge_sensitivity`); N_q(φ_ps) is that of a
    weightless soil only: with self-weight and q0 ≪ γB a small surcharge changes the mechanism,
    and dq_u/dq0 is 2–3 N_q (measured, fem/README.md). A Drucker-Prager potential (no envelope
    theorem) keeps N_q.
    """
    sensitivity = result.surcharge_sensitivity if result is not None else math.nan
    if dilatancy_deg is not None or not math.isfinite(sensitivity):
        sensitivity = prandtl_nq(phi_ps)
    return shift * (sensitivity - 1.0)


def reason(result: FootingResult, width: float) -> str:
    """Why a run ended, in words: "plateau", or "stalled at s/B = …", "attempt budget …", "maximum settlement …"."""
    at = f"s/B = {100.0 * result.settlement[-1] / width:.3g} %"
    return {"plateau": "plateau",
            "stalled": f"stalled at {at} (failed or vanishing increments)",
            "attempt_budget": f"attempt budget spent at {at}",
            "max_settlement": f"maximum settlement reached without a plateau ({at})"}[result.termination]


def assemble(surface, dilatancy_deg: float | None, h_edge: float, footing_kw: dict, own: FootingResult,
             equivalent: FootingResult | None) -> LimitLoad:
    """The LimitLoad of one criterion from its own run and, if made, its equivalent's."""
    surcharge = footing_kw.get("surcharge", 0.0)
    shift = apex_shift(footing_kw.get("gamma", 0.0), h_edge, surcharge, surface.attraction)
    rounding = apex_rounding(surface, shift, surcharge, dilatancy_deg)
    phi_ps, _ = plane_strain_friction_angle(surface, dilatancy_deg)
    correction = shift_correction(shift, own, phi_ps, dilatancy_deg)
    capacity = own.bearing_capacity - correction if own.limit_reached else math.nan
    eq_capacity = (equivalent.bearing_capacity - shift_correction(shift, equivalent, phi_ps, dilatancy_deg)
                   if equivalent is not None and equivalent.limit_reached else math.nan)
    return LimitLoad(capacity, reason(own, footing_kw["width"]), phi_ps, shift, rounding, correction,
                     eq_capacity, equivalent)


def limit_load(surface, elasticity: Elasticity, dilatancy_deg: float | None, h_edge: float, *,
               cross_check: bool = True, **footing_kw) -> tuple[FootingResult, LimitLoad]:
    """Own run of ``surface`` and, with ``cross_check`` for a Lode-dependent surface, its equivalent's.

    ``footing_kw`` go to :func:`fem.footing.analyse_footing` (``width`` required).
    """
    own = run("own", surface, elasticity, dilatancy_deg, h_edge, **footing_kw)
    equivalent = None
    if cross_check and lode_dependent(surface):
        equivalent = run("equivalent", surface, elasticity, dilatancy_deg, h_edge, **footing_kw)
    return own, assemble(surface, dilatancy_deg, h_edge, footing_kw, own, equivalent)
