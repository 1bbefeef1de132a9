"""The fem stage: the chosen criterion, MC and DP in the same strip footing.

Contract
--------
``footing(settings, criteria_json)`` is a pure function of the ``[fem]`` settings
(:class:`fem.settings.FootingSettings`) and the ``criteria.json`` mapping (read by the pipeline
through ``criteria.export.read_criteria_json``). It returns ``(dataset, vtu)``: the
``xarray.Dataset`` of :mod:`fem.output` (one ``criterion`` entry per run, the chosen one first)
and the ``meshio.Mesh`` of the chosen criterion's final state. It writes no file: the pipeline
writes ``footing.nc`` and calls :func:`fem.output.write_vtu` for ``footing.vtu``.

Resolution of the inputs
------------------------
* Criteria: the chosen one (top level of criteria.json), then ``settings.compare`` (MC, DP by
  default) from ``criteria.json["criteria"]``; a comparison criterion missing from the file is
  matched to the chosen one in triaxial compression (MC(φ_c, c), DP compression cone) and the
  dataset attribute ``comparison_source`` says so.
* Elasticity: ``settings.young``/``poisson`` if set, else ``criteria.json["elastic"]`` (E, ν).
* Flow: ``settings.dilatancy`` = "associated", an angle ψ, or "dem" (ψ from
  ``criteria.json["dilatancy"]["psi_deg"]``), with a Drucker–Prager plastic potential. A negative
  DEM angle (a contractive sample at its failure state) is taken as ψ = 0: a perfectly plastic
  limit-load analysis describes steady plastic flow at constant strength, i.e. the critical
  state, where the volume no longer changes; continued compaction at constant strength is not a
  limit state (and a compactive potential makes the flow problem ill-posed). The clamp is logged
  and recorded in the attributes ``dilatancy_dem_deg`` and ``dilatancy_clamped``. With
  ``settings.nonassociated = "davis"`` (default) a ψ below the criterion's in-plane φ is analysed
  with associated flow on Davis's equivalent section (:func:`fem.equivalent.davis_equivalent`).
* Limit load: :mod:`fem.limit` — every criterion's own run to its plateau (apex shift and its
  correction, hyperbolic apex of a smooth cone) and, for a Lode-dependent section, its
  plane-strain Mohr-Coulomb equivalent as a cross-check column, never as the answer.
* K0: ``settings.K0``, or by default Jaky's 1 − sin φ_min with φ_min the *smallest* compression
  friction angle among all the criteria run. All runs share one geostatic state, and a fitted
  comparison criterion (e.g. a DP cone) can be weaker in compression than the chosen one; since
  Jaky's K0 = 1 − sin φ lies above the active K_a = (1 − sin φ)/(1 + sin φ) for every φ > 0 and
  the geostatic state is a triaxial-compression state, 1 − sin φ_min is inside every one of the
  surfaces. An explicit K0 outside any of them is an error naming that criterion.
* One mesh for all runs, sized by the largest compression friction angle among them, so that the
  bearing capacities differ only by the criterion.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import xarray as xr

from fem import limit
from fem.assembly import Discretisation
from fem.equivalent import davis_equivalent
from fem.footing import check_geostatic
from fem.material import SoilModel
from fem.mesh import footing_mesh
from fem.output import CriterionRun, SensitivityRun, build_dataset, vtu_mesh
from fem.plane_strain import Elasticity
from fem.settings import FootingSettings

log = logging.getLogger(__name__)


class FootingInputError(ValueError):
    """criteria.json and the [fem] settings do not define a footing analysis; names the key."""


def _criteria(settings: FootingSettings, criteria_json: dict):
    from criteria.export import chosen_criterion, criterion_named
    from criteria.errors import CriteriaFileError
    from criteria import DruckerPrager, MohrCoulomb

    chosen = chosen_criterion(criteria_json)
    runs = {chosen.name: chosen}
    derived = []
    phi_c = float(chosen.friction_angle(-30.0))
    cohesion = chosen.attraction * math.tan(math.radians(phi_c))
    for name in settings.compare:
        if name in runs:
            continue
        try:
            runs[name] = criterion_named(criteria_json, name)
        except CriteriaFileError:
            if name == "MC":
                runs[name] = MohrCoulomb(phi_deg=phi_c, c=cohesion)
            elif name == "DP":
                runs[name] = DruckerPrager.matched(phi_deg=phi_c, c=cohesion, variant="compression")
            else:
                raise FootingInputError(f"compare: criterion {name!r} is not in criteria.json") from None
            derived.append(name)
    return chosen, runs, derived


def _elasticity(settings: FootingSettings, criteria_json: dict) -> Elasticity:
    elastic = criteria_json.get("elastic") or {}
    young = settings.young if settings.young is not None else elastic.get("E")
    poisson = settings.poisson if settings.poisson is not None else elastic.get("nu")
    if young is None or poisson is None:
        missing = "young" if young is None else "poisson"
        raise FootingInputError(f"{missing}: not set in [fem] (or --{missing}) and criteria.json has no "
                                f"elastic.{'E' if missing == 'young' else 'nu'}")
    return Elasticity(young=float(young), poisson=float(poisson))


def _dilatancy(value, criteria_json: dict) -> tuple[float | None, float | None]:
    """(ψ used, ψ measured by the DEM or None) of a dilatancy setting ("dem", "associated" or
    degrees); ψ used is None for associated flow."""
    if value == "associated":
        return None, None
    if value == "dem":
        dil = criteria_json.get("dilatancy") or {}
        psi = dil.get("psi_deg")
        if psi is None:
            raise FootingInputError("dilatancy: 'dem' needs dilatancy.psi_deg in criteria.json; "
                                    "set dilatancy to an angle or 'associated'")
        if not (isinstance(psi, (int, float)) and math.isfinite(psi) and -90.0 < psi < 90.0):
            raise FootingInputError(f"dilatancy: the DEM dilatancy angle {psi!r} deg is outside (-90, 90); "
                                    "set dilatancy to an angle or 'associated'")
        if psi < 0.0:
            log.warning("dilatancy: the DEM dilatancy angle %.3g deg is negative (contractive at failure); "
                        "the limit-load analysis uses psi = 0 (critical state)", psi)
        return max(float(psi), 0.0), float(psi)
    return float(value), None


def _footing_task(task):
    """One footing analysis of :func:`footing` (module level: it runs in a worker process too).

    ``kind`` "own" or "equivalent" (:func:`fem.limit.run`). The discretisation (scikit-fem bases)
    is dropped, to be rebuilt from the mesh by the caller: it is large and deterministic, and not
    all of it pickles.
    """
    name, kind, surface, elasticity, dilatancy_deg, h_edge, common = task
    result = limit.run(kind, surface, elasticity, dilatancy_deg, h_edge, **common)
    result.discretisation = None
    return name, kind, result


@dataclass(frozen=True)
class _Flow:
    """One flow rule of the chosen criterion's ψ sensitivity (``settings.dilatancy_sensitivity``)."""

    label: str  #: "ψ = 0°", "DEM ψ", "associated", ...
    dilatancy: float | None  #: deg, ψ analysed (None = associated); NaN where it cannot be resolved
    surface: object = None  #: the surface analysed (Davis's equivalent, or the criterion itself)
    flow: float | None = None  #: ψ of the analysed surface's potential (None = associated)
    reason: str = ""  #: why this flow is not run ("" = it is)


def _label(value) -> str:
    return {"dem": "DEM ψ", "associated": "associated"}.get(value) or f"ψ = {float(value):g}°"


def _sensitivity_flows(settings: FootingSettings, criteria_json: dict, chosen) -> list[_Flow]:
    flows = []
    for value in settings.dilatancy_sensitivity:
        try:
            psi, _ = _dilatancy(value, criteria_json)
        except FootingInputError as err:
            flows.append(_Flow(_label(value), math.nan, reason=str(err)))
            continue
        if settings.nonassociated == "davis" and psi is not None:
            flows.append(_Flow(_label(value), psi, davis_equivalent(chosen, psi).criterion, None))
        else:
            flows.append(_Flow(_label(value), psi, chosen, psi))
    return flows


def default_K0(friction_angles_deg) -> float:
    """Jaky's K0 = 1 − sin φ_min of the smallest compression friction angle (deg) among the runs.

    Inside every criterion of the runs: the geostatic state (σ_v, K0 σ_v, K0 σ_v) is a
    triaxial-compression state and 1 − sin φ > (1 − sin φ)/(1 + sin φ) = K_a(φ) ≥ K_a(φ_c) for
    every run's φ_c ≥ φ_min.
    """
    return 1.0 - math.sin(math.radians(min(friction_angles_deg)))


def footing(settings: FootingSettings, criteria_json: dict, map_tasks=None) -> tuple[xr.Dataset, object]:
    """Run the footing for the chosen criterion and the comparison criteria; see the module docstring.

    ``map_tasks(fn, tasks) -> list`` runs the independent analyses (default: one after the other;
    the pipeline passes its worker processes, :func:`pipeline.execute.run_tasks`); ``fn`` is a
    module-level function, the results do not depend on how it is mapped.

    Returns
    -------
    dataset : xarray.Dataset
        Variables of :data:`fem.output.VARIABLES`; attributes record the resolved inputs.
    vtu : meshio.Mesh
        Final fields of the chosen criterion's run, for :func:`fem.output.write_vtu`.
    """
    chosen, runs, derived = _criteria(settings, criteria_json)
    elasticity = _elasticity(settings, criteria_json)
    psi, psi_dem = _dilatancy(settings.dilatancy, criteria_json)
    phi = {name: float(c.friction_angle(-30.0)) for name, c in runs.items()}
    davis = settings.nonassociated == "davis" and psi is not None
    surfaces, flows, davis_info = {}, {}, {}
    for name, c in runs.items():
        if davis:
            eq = davis_equivalent(c, psi)
            surfaces[name], flows[name], davis_info[name] = eq.criterion, None, eq
        else:
            surfaces[name], flows[name] = c, psi
    # K0 and its check from the surfaces analysed (Davis's are weaker than the fitted ones)
    phi_analysed = {name: float(c.friction_angle(-30.0)) for name, c in surfaces.items()}
    K0 = settings.K0 if settings.K0 is not None else default_K0(phi_analysed.values())
    soils = {name: SoilModel(criterion=c, elasticity=elasticity, dilatancy_deg=flows[name])
             for name, c in surfaces.items()}
    # Every run's geostatic state is checked before any run starts; F is convex along the
    # geostatic ray σ_v·(K0, 1, K0), so its ends (the surface and a deep point) bound it.
    sigma_v = settings.surcharge + np.array([0.0, settings.gamma * 100.0 * settings.width + 1e7])
    ray = np.stack([K0 * sigma_v, sigma_v, K0 * sigma_v, 0.0 * sigma_v], axis=1)
    for soil in soils.values():
        try:
            check_geostatic(soil, ray, K0)
        except ValueError as err:
            raise FootingInputError(str(err)) from None
    extent_phi = max(phi.values())
    h_edge = footing_mesh(settings.width, settings.mesh_level, None, phi_deg=extent_phi).h_edge
    common = dict(width=settings.width, gamma=settings.gamma, surcharge=settings.surcharge, rough=settings.rough,
                  K0=K0, mesh_level=settings.mesh_level, max_settlement=settings.max_settlement,
                  extent_phi_deg=extent_phi)
    # The own run of every criterion and, as a cross-check, the plane-strain Mohr-Coulomb
    # equivalent of each Lode-dependent section, all independent of each other.
    tasks = [(name, "own", surfaces[name], elasticity, flows[name], h_edge, common) for name in runs]
    tasks += [(name, "equivalent", surfaces[name], elasticity, flows[name], h_edge, common)
              for name in runs if limit.lode_dependent(surfaces[name])]
    # The chosen criterion at each flow of its ψ sensitivity, on the mesh of
    # settings.sensitivity_mesh_level: an own run, unless that flow is the main run's on the main
    # mesh, or its geostatic state (the shared K0) lies outside the surface.
    sensitivity = _sensitivity_flows(settings, criteria_json, chosen)
    level = settings.mesh_level if settings.sensitivity_mesh_level is None else settings.sensitivity_mesh_level
    h_edge_flows = footing_mesh(settings.width, level, None, phi_deg=extent_phi).h_edge
    common_flows = {**common, "mesh_level": level}
    same = {}  # flow index -> index of the flow whose run it shares (-1: the main run)
    for k, f in enumerate(sensitivity):
        if f.reason:
            continue
        if f.dilatancy == psi and level == settings.mesh_level:
            same[k] = -1
            continue
        first = next((j for j in range(k) if not sensitivity[j].reason and sensitivity[j].dilatancy == f.dilatancy), None)
        if first is not None:
            same[k] = same.get(first, first)
            continue
        try:
            check_geostatic(SoilModel(criterion=f.surface, elasticity=elasticity, dilatancy_deg=f.flow), ray, K0)
        except ValueError as err:
            sensitivity[k] = _Flow(f.label, f.dilatancy, reason=str(err))
            continue
        tasks.append((k, "sensitivity", f.surface, elasticity, f.flow, h_edge_flows, common_flows))
    done = (map_tasks or (lambda fn, items: [fn(item) for item in items]))(_footing_task, tasks)
    own = {name: r for name, kind, r in done if kind == "own"}
    equivalents = {name: r for name, kind, r in done if kind == "equivalent"}
    extra = {k: r for k, kind, r in done if kind == "sensitivity"}
    disc = Discretisation(own[chosen.name].mesh.mesh)  # the fields of the runs (VTU, sizes); one mesh for all
    records = []
    for name in runs:
        result = own[name]
        result.discretisation = disc
        load = limit.assemble(surfaces[name], flows[name], h_edge, common, result, equivalents.get(name))
        records.append(CriterionRun(name=name, result=result, limit=load, friction_angle=phi[name],
                                    dilatancy=psi, davis=davis_info.get(name)))
    flow_runs = []
    for k, f in enumerate(sensitivity):
        j = same.get(k, k)
        if j >= 0 and sensitivity[j].reason:
            flow_runs.append(SensitivityRun(f.label, f.dilatancy, None, None, sensitivity[j].reason))
        elif j == -1:  # the main run's flow
            flow_runs.append(SensitivityRun(f.label, f.dilatancy, records[0].result, records[0].limit))
        else:
            load = limit.assemble(f.surface, f.flow, h_edge_flows, common_flows, extra[j], None)
            flow_runs.append(SensitivityRun(f.label, f.dilatancy, extra[j], load))
    first = records[0].result
    attrs = {
        "chosen": chosen.name,
        "flow": "associated" if psi is None else
        ("associated, Davis equivalent of the Drucker-Prager potential" if davis else "drucker_prager_potential"),
        "width": settings.width, "gamma": settings.gamma, "surcharge": settings.surcharge,
        "rough": int(settings.rough), "K0": K0,
        "K0_source": "settings" if settings.K0 is not None else
        f"Jaky 1 - sin(phi_min), phi_min = {min(phi_analysed.values()):.4g} deg "
        f"({min(phi_analysed, key=phi_analysed.get)}{', Davis' if davis else ''})",
        "dilatancy_dem_deg": np.nan if psi_dem is None else psi_dem,
        "dilatancy_clamped": int(psi_dem is not None and psi_dem < 0.0), "young": elasticity.young, "poisson": elasticity.poisson,
        "mesh_level": settings.mesh_level, "sensitivity_mesh_level": level, "max_settlement": settings.max_settlement,
        "comparison_source": ("matched to the chosen criterion in compression: " + ", ".join(derived))
        if derived else "criteria.json",
        "model_length": first.mesh.length, "model_depth": first.mesh.depth,
    }
    others = {name: own[name] for name in runs if name != chosen.name and name == "MC"}
    return build_dataset(records, attrs, flow_runs), vtu_mesh(own[chosen.name], others)
