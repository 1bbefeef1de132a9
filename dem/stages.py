"""The stage functions of the apparatus that the pipeline calls (DESIGN.md stages 1–3).

Both are pure functions of their inputs returning an ``xarray.Dataset``; neither writes a file
(the pipeline stores the datasets atomically with its provenance).

* :func:`sample_stage` — a consolidated sample: generated (:func:`dem.sample.build_sample`) or
  imported from a packing text file and consolidated to p0 with the material's friction.
  Returns the restartable ``sample.nc`` dataset (:func:`dem.sample_io.sample_dataset`).
* :func:`path_stage` — ONE stress path from that sample; the pipeline runs paths in parallel
  processes and concatenates them along ``path`` (:func:`dem.records.concat_paths`).

Both run the engine on one thread (:func:`dem.jit.set_threads`, restored on return): paths are
parallel across processes already; results are then bit-for-bit the same whatever the machine's
core count (the engine's reductions depend on the thread count in the last digits); and on cores
shared with other work, every step of the threaded ``prange`` loops waits at a barrier for the
slowest thread, which costs far more than the second thread gains.
"""
from __future__ import annotations

import math
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import numpy as np
import xarray as xr

from .contact import law_vector
from .drivers import PathError, loading_strain_rate, run_path
from .engine import critical_timestep, make_state, reorder_for_locality
from .jit import set_threads
from .params import ContactLaw, LoadingSettings, ParameterError, PathSpec, SampleSettings, SizeDistribution
from .records import path_dataset, settings_attrs, software_version
from .sample import (ConsolidationError, check_predicted_stiffness, check_stiffness, consolidate_to,
                     consolidation_strain_rate)
from .sample_io import SampleFileError, read_packing, sample_dataset, state_from_dataset
from .stress_paths import AXES, path_layout

#: chunk of steps between two checks of the consolidation criteria
CONSOLIDATION_CHUNK = 500
#: consolidation of an imported packing gives up after this many steps
MAX_CONSOLIDATION_STEPS = 2_000_000


@contextmanager
def one_thread():
    """Run the engine on one thread inside the block; the previous thread count is restored."""
    previous = set_threads(None)
    set_threads(1)
    try:
        yield
    finally:
        set_threads(previous)


def consolidate(state, contact: ContactLaw, sample: SampleSettings, *, max_steps: int = MAX_CONSOLIDATION_STEPS,
                max_strain_rate: float | None = None) -> dict:
    """Isotropic servo consolidation of an imported packing ``state`` to ``sample.p0`` with the
    material's friction: the last step of :func:`dem.sample.build_sample`
    (:func:`dem.sample.consolidate_to`, same criteria, same wall speed limit from the inertial
    number, d̄ the packing's mean diameter), behind the same stiffness guards.

    Returns a dict of the steps run and the final errors; raises :class:`ConsolidationError`.
    """
    p0 = sample.p0
    if sample.target_void_ratio is not None:  # its density is the file's; not ignored silently
        raise ParameterError("target_void_ratio", "applies to generated samples; an imported packing is "
                                                  "consolidated at the density it brings")
    check_predicted_stiffness(p0, contact.young)
    state.law = law_vector(contact)
    state.damping = sample.damping
    # the z = 12 bound holds for contacts that form while the packing closes
    state.dt = min(critical_timestep(state, safety=sample.dt_safety),
                   critical_timestep(state, safety=sample.dt_safety, coordination=12))
    if max_strain_rate is None:
        max_strain_rate = consolidation_strain_rate(2.0 * float(state.radius.mean()), p0, contact.density)
    steps, err, unbalanced = consolidate_to(state, p0, sample, max_strain_rate=max_strain_rate,
                                            chunk=CONSOLIDATION_CHUNK, max_steps=max_steps)
    check_stiffness(state, p0, contact.young, stage="consolidation")
    state.wall_vel[:] = 0.0
    return {"consolidation_steps": steps, "stress_error": err, "unbalanced": unbalanced}


def sample_stage(contact: ContactLaw, sizes: SizeDistribution, sample: SampleSettings,
                 packing: str | Path | None = None) -> xr.Dataset:
    """The consolidated sample (DESIGN.md stage 1) as the restartable ``sample.nc`` dataset.

    Parameters
    ----------
    contact, sizes, sample : the material file's ``[contact]``, ``[sizes]``, ``[sample]``
    packing : optional ``x y z r`` text file (m; ``# box x0 y0 z0 x1 y1 z1``) to consolidate
        instead of a generated cloud; its radii are used as they are (``sizes`` is then unused)

    Returns
    -------
    xr.Dataset, see :mod:`dem.sample_io`; attributes carry the settings, seed, p0, source, steps,
    wall time and version.
    """
    t0 = time.perf_counter()
    if packing is None:
        from .sample import build_sample  # compiles its kernels only when a sample is built

        with one_thread():
            state, info = build_sample(contact, sizes, sample)
        source = "generated"
    else:
        pk = read_packing(packing)
        if len(pk.radius) < 2:
            raise SampleFileError(f"{packing}: a packing needs at least two spheres")
        state = make_state(pk.pos, pk.radius, pk.wall_pos, law_vector(contact), damping=sample.damping,
                           dt_safety=sample.dt_safety)
        reorder_for_locality(state)  # rows by grid cell; ``ids`` keep the file's order
        with one_thread():
            info = consolidate(state, contact, sample)
        source = f"packing {Path(packing).name}"
    wall_time = time.perf_counter() - t0
    attrs = {"stage": "sample", "source": source, "seed": sample.seed, "p0": sample.p0,
             "wall_time_total": wall_time, "software_version": software_version()}
    attrs.update({f"info_{k}": float(v) for k, v in info.items() if isinstance(v, (int, float))})
    attrs.update(settings_attrs("contact", contact))
    attrs.update(settings_attrs("sizes", sizes))
    attrs.update(settings_attrs("sample", sample))
    return sample_dataset(state, attrs=attrs)


def _check_same_contact_law(sample_ds: xr.Dataset, contact: ContactLaw) -> None:
    """Refuse to load a sample with another contact law than the one it was made and consolidated
    with: its contact forces would not be in equilibrium with the new law (a silent wrong result)."""
    for key, value in settings_attrs("contact", contact).items():
        if key == "contact_rolling_form":  # samples written before the choice existed are incremental
            stored = sample_ds.attrs.get(key, "incremental")
        elif key not in sample_ds.attrs:
            continue  # a sample written before this field existed
        else:
            stored = sample_ds.attrs[key]
        same = (math.isclose(float(stored), float(value), rel_tol=1e-12, abs_tol=0.0)
                if isinstance(value, (int, float)) and not isinstance(value, bool)
                and isinstance(stored, (int, float, np.number)) else str(stored) == str(value))
        if not same:
            field = key.removeprefix("contact_")
            raise ParameterError("contact", f"{field} = {value!r} differs from the sample's {stored!r}: a sample is "
                                            "loaded with the contact law it was made with; rebuild the sample")


def path_stage(sample_ds: xr.Dataset, spec: PathSpec, contact: ContactLaw, loading: LoadingSettings,
               max_shear_strain: float, progress: Callable[[float, float], None] | None = None) -> xr.Dataset:
    """ONE stress path from the consolidated sample (DESIGN.md stages 2–3).

    Parameters
    ----------
    sample_ds : the :func:`sample_stage` dataset
    spec : the path (held quantity and b)
    contact : the material's contact law (the one the sample was made with)
    loading : control mode, loading rate, record interval, damping, time-step safety, …
    max_shear_strain : ε_q at which the path ends (0.10 meridian, 0.20 deviatoric by default)
    progress : optional callable(ε_q, q/p) called at every record

    Returns
    -------
    xr.Dataset with dims ``path`` (1) × ``record``, the variables of
    :data:`dem.records.PATH_RECORDS` and :data:`dem.records.PATH_INFO`.

    Raises
    ------
    dem.drivers.PathError
        on NaN, energy blow-up, an escaping particle or a path that stalls (one line).
    """
    if "p0" not in sample_ds.attrs:
        raise SampleFileError("sample dataset: attribute 'p0' missing (not made by sample_stage)")
    p0 = float(sample_ds.attrs["p0"])
    _check_same_contact_law(sample_ds, contact)
    state = state_from_dataset(sample_ds)
    state.law = law_vector(contact)
    layout = path_layout(spec, p0)
    with one_thread():
        run = run_path(state, layout, loading, max_shear_strain, progress=progress)
    rate = run.strain_rate
    d_mean = 2.0 * float(state.radius.mean())
    inertial = rate * d_mean * math.sqrt(contact.density / p0)
    attrs = {"stage": "path", "control_mode": loading.control, "strain_rate": rate, "inertial_number": inertial,
             "damping": loading.damping, "timestep": run.dt_initial, "dt_safety": loading.dt_safety,
             "max_shear_strain": float(max_shear_strain),
             "p0": p0, "seed": sample_ds.attrs.get("seed", "none"), "n_particles": int(state.n),
             "sample_porosity": float(sample_ds["porosity"]), "software_version": software_version()}
    attrs.update(settings_attrs("contact", contact))
    attrs.update(settings_attrs("loading", loading))
    info = {"hold": spec.hold, "b_target": float(spec.b), "driven_axis": AXES[layout.driven_axis],
            "end_reason": run.end_reason, "end_message": run.message, "timestep": float(run.dt)}
    return path_dataset(spec.name, run.columns, info, attrs=attrs)


__all__ = ["sample_stage", "path_stage", "consolidate", "one_thread", "ConsolidationError", "PathError",
           "loading_strain_rate"]
