"""Elastic–perfectly plastic soil: the stress update of all quadrature points at once.

Contract
--------
``SoilModel.update(stress_n, strain_increment)`` maps committed stresses (M, 4) and strain
increments (M, 4) — compression positive, components ``(xx, yy, zz, xy)`` as in
:mod:`fem.plane_strain` — to the new stresses, the algorithmic tangent ``∂σ/∂ε`` (M, 4, 4), the
plastic strain increments and the kind of return of every point. The yield surface is any
``criteria`` object; the flow rule is associated or a Drucker-Prager potential of dilatancy ψ.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fem.plane_strain import Elasticity, component_tangent, principal, recompose
from fem.return_map import SurfaceGeometry, needs_geometry, return_map


@dataclass(frozen=True)
class StressUpdate:
    """Result of :meth:`SoilModel.update` (shapes for M points)."""

    stress: np.ndarray  #: (M, 4) Pa
    tangent: np.ndarray  #: (M, 4, 4) Pa, ∂σ/∂ε with engineering shear strain
    plastic_strain: np.ndarray  #: (M, 4) -, plastic strain increment (engineering shear)
    kind: np.ndarray  #: (M,) int8, see fem.return_map
    iterations: int  #: largest local iteration count


@dataclass(frozen=True)
class SoilModel:
    """Linear elasticity with a perfectly plastic yield surface.

    Parameters
    ----------
    criterion : criteria object
        The yield surface (compression positive).
    elasticity : Elasticity
    dilatancy_deg : float or None
        ψ of the Drucker-Prager plastic potential, deg; None for associated flow.
    """

    criterion: object
    elasticity: Elasticity
    dilatancy_deg: float | None = None
    geometry: SurfaceGeometry | None = field(init=False, repr=False)  #: None for a surface with a rounded apex

    def __post_init__(self):
        if self.dilatancy_deg is not None and not (np.isfinite(self.dilatancy_deg) and 0.0 <= self.dilatancy_deg < 90.0):
            raise ValueError(f"dilatancy: angle must be in [0, 90) degrees, got {self.dilatancy_deg!r}")
        object.__setattr__(self, "geometry", SurfaceGeometry.of(self.criterion) if needs_geometry(self.criterion) else None)

    @property
    def flow(self) -> str:
        """'associated' or 'psi=<deg>'."""
        return "associated" if self.dilatancy_deg is None else f"psi={self.dilatancy_deg:g}"

    def yield_value(self, stress: np.ndarray) -> np.ndarray:
        """F (M,) Pa of component stresses (M, 4)."""
        return self.criterion.yield_function(principal(stress).values)

    def update(self, stress_n: np.ndarray, strain_increment: np.ndarray) -> StressUpdate:
        """Elastic predictor, return mapping, consistent tangent; see the module docstring."""
        D = self.elasticity.stiffness()
        trial = stress_n + strain_increment @ D.T
        frame = principal(trial)
        result = return_map(frame.values, self.criterion, self.elasticity, self.dilatancy_deg, self.geometry)
        stress = recompose(result.stress, frame)
        T = component_tangent(frame, result.stress, result.tangent)
        tangent = np.einsum("mij,jk->mik", T, D)
        plastic = (trial - stress) @ self.elasticity.compliance().T
        return StressUpdate(stress=stress, tangent=tangent, plastic_strain=plastic, kind=result.kind,
                            iterations=result.iterations)
