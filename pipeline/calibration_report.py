"""The calibration's report: ``calibration.md`` and ``figures/calibration_search.png`` in the run directory.

Drawn from the search dataset and the result alone: lab and calibrated curves overlaid (q and ε_v
against ε_a, one colour per confining stress), the misfit of every evaluation in search order, a
table of the misfit per curve and of peak q/p, E50, ε_v at the peak and the peak friction angle
(lab against calibrated), each parameter's calibrated value with its posterior spread, and the
pairs the data cannot tell apart.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline import calibration_search as cs
from pipeline.calibration_settings import PARAMETERS
from pipeline.report import _pyplot, _save

KPA = 1e-3
REPORT_FILE = "calibration.md"
FIGURE_FILE = "figures/calibration_search.png"  #: not figures/calibration.png, the report's CD check
UNITS = {"young": ("MPa", 1e-6), "stiffness_ratio": ("-", 1.0), "friction_deg": ("deg", 1.0),
         "rolling_beta": ("-", 1.0), "compaction_friction_deg": ("deg", 1.0)}


def calibration_figure(result, lab, dataset, target: Path) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    k = int(np.flatnonzero(dataset["role"].values == "calibrated")[0])
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (t, raw) in enumerate(zip(lab.targets, lab.raw)):
        c = colours[j % len(colours)]
        label = f"{t.p0 * KPA:g} kPa"
        grid = dataset["eps_a"].values[j]
        axes[0].plot(100 * raw["eps_a"], raw["q"] * KPA, "o", ms=3, color=c, alpha=0.6, label=f"lab {label}")
        axes[0].plot(100 * grid, dataset["sim_q"].values[k, j] * KPA, "-", color=c, label=f"calibrated {label}")
        axes[1].plot(100 * raw["eps_a"], 100 * raw["eps_v"], "o", ms=3, color=c, alpha=0.6)
        axes[1].plot(100 * grid, 100 * dataset["sim_eps_v"].values[k, j], "-", color=c)
    axes[0].set(xlabel="axial strain ε_a (%)", ylabel="deviator stress q (kPa)", title="q: lab (dots), calibrated (lines)")
    axes[1].set(xlabel="axial strain ε_a (%)", ylabel="volumetric strain ε_v (%, contraction +)", title="ε_v")
    axes[0].legend(fontsize=8)
    misfit = dataset["misfit"].values
    roles = dataset["role"].values
    idx = np.arange(len(misfit))
    design = np.array([r == "design" for r in roles])
    axes[2].semilogy(idx[design], misfit[design], "o", ms=4, label="designed start")
    refine = np.array([str(r).startswith("refine") for r in roles])
    axes[2].semilogy(idx[refine], misfit[refine], "s", ms=4, label="refinements")
    axes[2].semilogy([k], [misfit[k]], "*", ms=12, color="k", label="calibrated")
    axes[2].set(xlabel="evaluation", ylabel="misfit", title="search")
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    _save(fig, target)


def _fmt(v, digits=4) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v:.{digits}g}"


def _preparation(value, void_ratio="none") -> str:
    where = "each curve's own p0" if isinstance(value, str) else f"{float(value) * KPA:g} kPa"
    held = "" if isinstance(void_ratio, str) else f", brought there to the lab's void ratio {float(void_ratio):g}"
    return where + held + ("" if isinstance(value, str) else " and consolidated to each p0")


def write_calibration_report(target: Path, out: Path, result, lab, dataset, config) -> None:
    """Write ``calibration.md`` to ``target`` (a temporary path; the figure goes to ``out``)."""
    calibration_figure(result, lab, dataset, out / FIGURE_FILE)
    post = result.posterior
    lines = [f"# Calibration of {config.material.name}", "",
             f"From `{config.source}`: {len(lab.targets)} drained triaxial compression curves "
             f"({', '.join(f'{t.p0 * KPA:g} kPa' for t in lab.targets)}), "
             f"{result.evaluations} DEM evaluations of {int(dataset.attrs['n_particles'])} particles, each the mean "
             f"of {int(dataset.attrs['seeds_per_evaluation'])} sample seed(s) "
             f"(CD paths to ε_q = {float(dataset.attrs['strain_limit']):.3g}; packings expanded at "
             f"{_preparation(dataset.attrs['preparation_p0'], dataset.attrs.get('target_void_ratio', 'none'))}). "
             "Calibrated material: `calibrated.toml`; every evaluation: `calibration_search.nc`.", "",
             f"![lab and calibrated curves]({FIGURE_FILE})", "",
             "## Misfit per curve", "",
             "Mean squared residual on the curve's strain grid (uniform in √ε_a), q normalised by the lab "
             "curve's peak q, ε_v by its range; a curve's misfit is that of q plus that of ε_v.", "",
             "| term | misfit |", "| --- | --- |"]
    for name, value in zip(dataset["term"].values, result.curve_misfit):
        lines.append(f"| {name} | {_fmt(value)} |")
    lines.append(f"| mean (calibration misfit) | {_fmt(result.misfit)} |")
    if result.replicate_misfit is not None:
        lines.append(f"| the calibrated set's mean on other sample seeds against its own (seed-to-seed scatter) | "
                     f"{_fmt(result.replicate_misfit)} |")
    lines += ["", "## Lab against calibrated", "",
              "\"calibrated\" is the mean curve of the calibration's sample seeds, \"one seed ± sd\" the spread of "
              "a single sample's figures over those seeds, \"other seeds\" the mean curve of the noise check's "
              "seeds (not used by the search).", "",
              "| curve | | peak q/p | E50 (MPa) | ε_v at peak (%) | ε_a at peak (%) | peak φ (°) |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for name, s in result.summaries.items():
        rows = [("lab", s["lab"]), ("calibrated", s["calibrated"])]
        rows += [(f"other seeds ({g + 1})", v) for g, v in enumerate(s.get("other_seeds", []))]
        for which, v in rows:
            lines.append(f"| {name} | {which} | {_fmt(v['peak_q_over_p'])} | {_fmt(v['E50'] * 1e-6)} | "
                         f"{_fmt(100 * v['eps_v_at_peak'], 3)} | {_fmt(100 * v['eps_a_at_peak'], 3)} | "
                         f"{_fmt(v['peak_friction_deg'], 3)} |")
        seeds = s.get("calibrated_per_seed", [])
        if len(seeds) > 1:
            sd = {k: float(np.std([v[k] for v in seeds], ddof=1)) for k in seeds[0]}
            lines.append(f"| {name} | one seed ± sd | ± {_fmt(sd['peak_q_over_p'], 2)} | ± {_fmt(sd['E50'] * 1e-6, 2)} | "
                         f"± {_fmt(100 * sd['eps_v_at_peak'], 2)} | ± {_fmt(100 * sd['eps_a_at_peak'], 2)} | "
                         f"± {_fmt(sd['peak_friction_deg'], 2)} |")
    lines += ["", "## Parameters", "",
              f"Posterior: uniform prior on the box (log-uniform for {dataset.attrs['log_scale'] or 'none'}), "
              f"likelihood exp(−(m − m_min)/T) with T = {_fmt(post.temperature, 3)} (from the larger of the best "
              f"misfit and the seed-to-seed misfit, each curve's q and ε_v one observation), moments by importance "
              f"sampling of the surrogate ({post.effective_samples:.0f} effective samples).", "",
              "| parameter | calibrated | posterior mean | std | 5 %–95 % | prior box |",
              "| --- | --- | --- | --- | --- | --- |"]
    low = dict(zip(dataset["free_parameter"].values, dataset["prior_low"].values))
    high = dict(zip(dataset["free_parameter"].values, dataset["prior_high"].values))
    for n in post.names:
        unit, f = UNITS[n]
        lines.append(f"| {n} ({unit}) | {_fmt(f * post.best[n])} | {_fmt(f * post.mean[n])} | {_fmt(f * post.std[n], 2)} | "
                     f"{_fmt(f * post.q05[n])}–{_fmt(f * post.q95[n])} | {_fmt(f * low[n])}–{_fmt(f * high[n])} |")
    fixed = [n for n in PARAMETERS if n not in post.names]
    if fixed:
        lines.append("")
        lines.append("Fixed at the material file's value: " + ", ".join(f"{n} = {result.params[n]:.4g}" for n in fixed) + ".")
    pairs = post.correlated_pairs()
    lines += ["", "## Parameters the data cannot tell apart", ""]
    if pairs:
        lines.append(f"Posterior correlation above {cs.CORRELATED} in magnitude:")
        lines.append("")
        lines += [f"- {a} and {b}: {c:+.2f}" for a, b, c in pairs]
    else:
        lines.append(f"No pair correlates above {cs.CORRELATED} in magnitude.")
    lines += ["", "Correlation matrix (prior-scaled parameters):", "",
              "| | " + " | ".join(post.names) + " |", "| --- " * (len(post.names) + 1) + "|"]
    for i, n in enumerate(post.names):
        lines.append(f"| {n} | " + " | ".join(f"{post.correlation[i, j]:+.2f}" for j in range(len(post.names))) + " |")
    Path(target).write_text("\n".join(lines) + "\n", encoding="utf-8")
