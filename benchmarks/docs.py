"""The measured tables of ``docs/*.md``, rendered from ``benchmarks/results/*.json``.

A docs file holds each generated table between two markers::

    <!-- table: NAME -->
    ...
    <!-- end: NAME -->

``python -m benchmarks.docs`` rewrites every such block from the JSON the benchmarks wrote, so
the figures in the docs are the figures in the results and cannot drift from them;
``python -m benchmarks.docs --check`` only reports the stale files (exit 1), which is what the
test suite runs. A table is added by writing its renderer here (``TABLES``) and its markers in a
docs file. Text outside the markers is left as it is.

Where and when a figure was measured (the commit, the machine's load) is part of its result file,
not of the prose: a ``provenance`` block lists, for every result file its page reads or names,
the commits and load averages that file records, so the prose says neither.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
DOCS = ROOT / "docs"

_BLOCK = re.compile(r"(<!-- table: (?P<name>[\w.-]+) -->\n)(?P<body>.*?)(<!-- end: (?P=name) -->)", re.S)


#: the result files read while one docs file is rendered, for its ``provenance`` block
_read: set[str] = set()


def _load(results: Path, name: str) -> dict:
    _read.add(name)
    return json.loads((results / name).read_text())


def _table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    rule = align or " | ".join("---" for _ in header)
    lines = ["| " + " | ".join(header) + " |", "| " + rule + " |"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _signed(x: float, digits: int = 2) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:+.{digits}f}".replace("-", "−")


def _sci(x: float, digits: int = 2) -> str:
    mantissa, exponent = f"{x:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


# --- performance ---------------------------------------------------------------------------------

#: the speed goals of the DEM engine: targets to compare with, not results
THROUGHPUT_GOALS = {"vs_yade_2000": 7.0, "vs_yade_8000": 6.0, "scaling": 1.3, "threads": 1.7, "compile_s": 15.0}


#: the phases of one step as dem_step_profile reports them, in the order of the table
PROFILE_PHASES = ("pair loop", "particle loop", "rebuild check", "servo", "energy books", "list rebuild",
                  "Python between calls")


def dem_step_profile(results: Path) -> str:
    """One step's cost by phase: instructions (callgrind) and wall-clock time, before and after."""
    now = _load(results, "dem_step_profile.json")
    before = _load(results, "dem_step_profile_before.json") if (results / "dem_step_profile_before.json").exists() \
        else None
    header = ["phase", "instructions per step", "share", "µs per step (wall clock)", "share"]
    if before:
        header += ["instructions per step, engine before", "share"]
    rows = []
    def cells(d, name, scale, unit):
        if name not in d:
            return ["in the particle loop", ""]
        return [f"{d[name] * scale:.1f}{unit}", f"{100 * d[name] / d['step in the compiled loop']:.1f} %"]

    for name in PROFILE_PHASES + ("step in the compiled loop",):
        row = [name if name != "step in the compiled loop" else "**one step** (compiled loop)"]
        row += cells(now["instructions"]["per_step"], name, 1e-3, " k")
        row += cells(now["wall_clock"]["per_step_s"], name, 1e6, "")
        if before:
            row += cells(before["instructions"]["per_step"], name, 1e-3, " k")
        rows.append(row)
    load = now["machine"]["load_average"][0]
    note = (f"N = {now['n']}, {now['candidate_pairs']} candidate pairs, one thread, "
            f"{now['rebuilds_per_step'] * 1000:.1f} Verlet rebuilds per 1000 steps; wall clock at load average "
            f"{load:.1f} on 2 cores.\n\n")
    return note + _table(header, rows)


def dem_compile(results: Path) -> str:
    """A cold start: the first call compiled from an empty Numba cache, this engine and the one
    it was compared with, best of the alternating repeats, and where the CPU time went."""
    d = _load(results, "dem_compile.json")
    labels = {"this tree": "this engine", "against": "the engine before"}
    parts = ("inline", "wrappers", "llvm_optimisation", "llvm_code_generation")
    rows = []
    for label, s in d["summary"].items():
        split = s["split_cpu_s_of_best"]
        rest = s["best_cold_cpu_s"] - sum(split.get(k, 0.0) for k in parts)
        met = "met" if s["best_cold_cpu_s"] <= THROUGHPUT_GOALS["compile_s"] else "**not met**"
        rows.append([labels.get(label, label), f"{s['best_cold_cpu_s']:.1f}",
                     ", ".join(f"{x:.1f}" for x in s["cold_cpu_s"]), f"{s['compilations']}"]
                    + [f"{split[k]:.2f}" if k in split else "" for k in parts]
                    + [f"{rest:.2f}", f"{s['cached_cpu_s']:.2f}", f"≤ {THROUGHPUT_GOALS['compile_s']:g} s {met}"])
    return (f"First `advance` and `measure` in a fresh process, {d['repeats']} alternating repeats; CPU seconds.\n\n"
            + _table(["engine", "best", "all repeats", "compilations", "Numba inlining", "wrappers",
                      "LLVM optimisation", "LLVM code generation", "Numba typing and lowering (rest)",
                      "from the cache", "goal"], rows))


def dem_throughput(results: Path) -> str:
    rows = []
    for n, goal in ((2000, "vs_yade_2000"), (8000, "vs_yade_8000")):
        d = _load(results, f"dem_throughput_n{n}.json")
        one = next(e for e in d["engine"] if e["threads"] == 1)
        ratio = one["particle_steps_per_s"] / d["yade"]["particle_steps_per_s"]
        met = "met" if ratio >= THROUGHPUT_GOALS[goal] else "**not met**"
        rows.append([f"`dem_throughput_n{n}.json`", f"{n}", _sci(one["particle_steps_per_s"]),
                     _sci(d["yade"]["particle_steps_per_s"]), f"{ratio:.1f}× Yade", f"≥ {THROUGHPUT_GOALS[goal]:g}× {met}"])
    cold = _load(results, "dem_throughput_n2000.json").get("compile", {}).get("cold", {})
    if "first_call_cpu_s" in cold:
        met = "met" if cold["first_call_cpu_s"] <= THROUGHPUT_GOALS["compile_s"] else "**not met**"
        rows.append(["`dem_throughput_n2000.json`", "", "", "",
                     f"compile from an empty cache: {cold['first_call_cpu_s']:.1f} s CPU ({cold['first_call_s']:.1f} s "
                     "wall at that load)", f"≤ {THROUGHPUT_GOALS['compile_s']:g} s {met}"])
    d = _load(results, "dem_throughput_scaling.json")
    ratio = d["cost_per_particle_step_ratio"]
    big = max(ratio, key=int)
    met = "met" if ratio[big] <= THROUGHPUT_GOALS["scaling"] else "**not met**"
    rows.append(["`dem_throughput_scaling.json`", f"2000 → {big}", "", "",
                 f"cost per particle-step {ratio[big]:.2f}×", f"≤ {THROUGHPUT_GOALS['scaling']:g}× {met}"])
    for name in ("dem_throughput_threads_n8000_idle.json", "dem_throughput_threads_n8000_passive.json"):
        d = _load(results, name)
        by = {e["threads"]: e["particle_steps_per_s"] for e in d["engine"]}
        if 2 not in by:
            by[2] = d["engine_all_repeats"]["2"][0]["particle_steps_per_s"]
        speedup = by[2] / by[1]
        met = "met" if speedup >= THROUGHPUT_GOALS["threads"] else "**not met**"
        rows.append([f"`{name}`", f"{d['n']}", f"{_sci(by[1])} (2 threads: {_sci(by[2])})", "",
                     f"2 threads / 1 = {speedup:.2f}×", f"≥ {THROUGHPUT_GOALS['threads']:g}× {met}"])
    return _table(["result file", "N", "ours, particle-steps/s, 1 thread", "Yade 2023.02a, 1 thread", "figure", "goal"],
                  rows)


def cd_path_vs_yade(results: Path) -> str:
    d = _load(results, "cd_path_vs_yade.json")
    ours, yade = d["ours"], d["yade"]
    perm = d["baseline_permuted_rows"]["curve_difference_ours_minus_this"]
    diff = d["curve_difference_ours_minus_yade"]

    def curves(c):
        return (f"q/p ≤ {c['ratio']['max_abs']:.3f} (rms {c['ratio']['rms']:.3f}), φ ≤ {c['phi_deg']['max_abs']:.2f}°, "
                f"ε_v ≤ {100 * c['eps_v']['max_abs']:.3f} %")

    rows = [
        ["wall time of the path", f"{ours['seconds']:.1f} s ({ours['steps']} steps)",
         f"{yade['seconds']:.1f} s ({yade['steps']} steps)",
         f"**{d['ratio_wall_time_yade_over_ours']:.1f}×** (CPU time {ours['cpu_seconds']:.1f} s vs "
         f"{yade['cpu_seconds']:.1f} s: {d['ratio_cpu_time_yade_over_ours']:.1f}×)"],
        ["peak q/p, φ_peak", f"{ours['peak']['q_over_p']:.4f}, {ours['peak']['phi_deg']:.2f}°",
         f"{yade['peak']['q_over_p']:.4f}, {yade['peak']['phi_deg']:.2f}°",
         f"Δφ = {_signed(d['difference_ours_minus_yade']['peak_phi_deg'])}°"],
        ["ε_a, ε_v at the peak", f"{100 * ours['peak']['eps_a']:.2f} %, {_signed(100 * ours['peak']['eps_v'])} %",
         f"{100 * yade['peak']['eps_a']:.2f} %, {_signed(100 * yade['peak']['eps_v'])} %", "on the plateau (below)"],
        ["curves at the same ε_a, ours − Yade", "", "", curves(diff)],
        ["ours − ours with rows permuted (chaos floor)", "", "", curves(perm)],
    ]
    return _table(["", "ours", "Yade 2023.02a", ""], rows)


def apparatus_paths(results: Path) -> str:
    d = _load(results, "apparatus_paths.json")
    diff = {r["path"]: r["max_rel_diff_q_below_80pct_peak"] for r in d["stress_vs_mixed"]}
    rows = []
    for r in d["paths"]:
        errors = r.get("errors") or {}
        held = max((v for v in errors.values() if v is not None), default=None)
        rows.append([r["path"], r["control"], f"{r['wall_time_s']:.1f}", f"{r['steps']}",
                     f"{r['peak_q_over_p']:.3f}" if r.get("peak_q_over_p") is not None else "—",
                     f"{100 * held:.2f}" if held is not None else "—",
                     f"{100 * diff[r['path']]:.1f}" if r["control"] == "stress" and r["path"] in diff else "",
                     r["end_reason"]])
    return (f"N = {d['n_particles']}, seed {d['seed']}, sample {d['sample_wall_time_s']:.1f} s "
            f"(porosity {d['porosity']:.3f}), I = {d['inertial_number']:g}, one thread.\n\n"
            + _table(["path", "control", "seconds", "steps", "peak q/p", "max held-stress error %",
                      "stress vs mixed, q below 80 % of peak, max %", "end"], rows))


def criteria_evaluation(results: Path) -> str:
    d = _load(results, "criteria_evaluation.json")
    ev, fits = d["evaluation_ns_per_point"], d["fit_seconds"]
    sizes = sorted(fits, key=int)
    rows = [[name, f"{v['F']:.0f}", f"{v['grad']:.0f}", f"{v['hess']:.0f}"]
            + [f"{1e3 * fits[s][name]:.1f}" for s in sizes] for name, v in ev.items()]
    return _table(["criterion", "F, ns/point", "gradient, ns/point", "Hessian, ns/point"]
                  + [f"fit of {s} points, ms" for s in sizes], rows)


# --- fidelity ------------------------------------------------------------------------------------

def speed_vs_error(results: Path) -> str:
    d = _load(results, "speed_vs_error.json")
    ref = d["reference"]
    paths = list(ref["phi_peak_deg"])
    reference = ref["setting"]
    base = dict(n_particles=2000, inertial_number=1e-3, dt_safety=0.3, damping=0.2, control="mixed",
                equilibrium_tolerance=1e-3)
    quick = dict(base, n_particles=500, inertial_number=3e-3)

    def label(setting):
        if setting == reference:
            return "**fine** = reference"
        if setting == quick:
            return "**quick**: N = 500, I = 3e-3"
        if setting == base:
            return "**default**: N = 2000, I = 1e-3"
        parts = [f"N = {setting['n_particles']}"]
        for key, name in (("inertial_number", "I"), ("dt_safety", "dt safety"), ("damping", "damping")):
            if setting[key] != base[key] or (key == "inertial_number" and setting["n_particles"] != 2000):
                parts.append(f"{name} = {setting[key]:g}" if key != "inertial_number" else f"I = {setting[key]:g}")
        if setting["control"] != "mixed":
            parts.append(f"{setting['control']} control")
        return ", ".join(parts)

    rows = []
    for row in sorted(d["table"], key=lambda r: (r["setting"] != quick, r["setting"] != reference,
                                                   r["setting"]["n_particles"], r["seconds"])):
        name = label(row["setting"]) + (f" ({row['n_seeds']} seeds)" if row["n_seeds"] > 1 else "")
        paired = row.get("paired_effect_vs_base_deg")
        paired_text = ("0" if row["setting"] == base else
                       ", ".join(_signed(paired[p], 1) for p in paths) if paired else "—")
        rows.append([name, f"{row['seconds']:.0f}", f"{row['cost_vs_reference']:.3g}"]
                    + [_signed(row["phi_peak_error_deg"][p]) for p in paths] + [paired_text])
    rows.append(rows.pop(next(i for i, r in enumerate(rows) if r[0].startswith("**fine**"))))
    head = ("Reference (" + f"{ref['seeds']} seeds, N = {reference['n_particles']}, I = {reference['inertial_number']:g}): "
            + ", ".join(f"{p} {v['mean']:.2f} ± {v['seed_std']:.2f}°" for p, v in ref["phi_peak_deg"].items())
            + " (mean ± seed-to-seed standard deviation).\n\n")
    return head + _table(["setting", "seconds", "cost / reference"] + [f"Δφ {p}" for p in paths]
                         + ["paired effect vs the default (same sample)"], rows)


FEATURE_ORDER = ("default", "default_repeat", "rolling_off", "twisting_on", "energy_every_step", "energy_off",
                 "record_finer", "record_coarser", "love_weber", "skin_0.05", "skin_0.2", "skin_0.4")
#: the names of the per-step timing entries, which ``feature_costs`` keys by description
STEP_TIMING = {"default": "default", "rolling_off": "rolling off", "twisting_on": "twisting on",
               "energy_every_step": "energy every step", "energy_off": "energy off", "skin_0.05": "skin 0.05",
               "skin_0.2": "skin 0.2", "skin_0.4": "skin 0.4"}


def feature_costs(results: Path) -> str:
    d = _load(results, "feature_costs.json")
    variants, timing = d["variants"], d["timing"]["variants"]
    paths = d["paths"]
    rows = []
    for key in FEATURE_ORDER:
        if key not in variants:
            continue
        v = variants[key]
        step = timing.get(STEP_TIMING.get(key, ""), {}).get("ratio_min")
        phi = [f"{v['phi_peak_deg'][p]:.2f}° ({_signed(v['phi_change_deg'][p])})" for p in paths]
        dil = ", ".join(f"{v['dilatancy_rate'][p]:.3f}".replace("-", "−") for p in paths)
        rows.append([f"`{key}`: {d['descriptions'][key]}", f"{v['seconds']:.1f}", f"{v['seconds_ratio']:.2f}",
                     f"{step:.3f}" if step is not None else "—"] + phi + [dil])
    return (f"N = {d['n_particles']}, seed {d['seed']}; per-step ratios from {d['timing']['rounds']} rounds × "
            f"{d['timing']['steps']} CD steps from ε_q = {d['timing']['from_eps_q']:g}, minimum over the rounds.\n\n"
            + _table(["variant", "s, " + " + ".join(paths), "× default", "per step"]
                     + [f"φ_peak {p} (Δ)" for p in paths] + ["dε_v/dε_q at peak, " + ", ".join(paths)], rows))


def feature_costs_seed2(results: Path) -> str:
    d = _load(results, "feature_costs_seed2.json")
    paths = d["paths"]
    rows = [[f"`{key}`", f"{v['seconds']:.1f}"] + [f"{v['phi_peak_deg'][p]:.2f}° ({_signed(v['phi_change_deg'][p])})"
                                                    for p in paths]
            for key, v in d["variants"].items()]
    return (f"Seed {d['seed']}, N = {d['n_particles']}.\n\n"
            + _table(["variant", "s, " + " + ".join(paths)] + [f"φ_peak {p} (Δ)" for p in paths], rows))


def apparatus_rate(results: Path) -> str:
    d = _load(results, "apparatus_rate.json")
    rows = [[f"{r['inertial_number']:g}", f"{r['strain_rate']:.3g}", f"{r['wall_time_s']:.1f}", f"{r['steps']}",
             f"{r['peak_q_over_p']:.3f}", f"{100 * r['d_peak_rel']:.1f}", f"{100 * r['d_end_rel']:.1f}",
             f"{100 * r['d_end_eps_v']:.3f}", f"{r['cost_vs_ref']:.3f}"] for r in d["rows"]]
    return (f"{d['path']}, N = {d['n_particles']}, seed {d['seed']}, to ε_q = {d['max_shear_strain']:g}; "
            "differences against the slowest rate.\n\n"
            + _table(["I", "ε̇, 1/s", "seconds", "steps", "peak q/p", "Δ peak q/p %", "Δ end q/p %",
                      "Δ end ε_v, %", "cost / slowest"], rows))


# --- fem -----------------------------------------------------------------------------------------

def fem_mesh_study(results: Path) -> str:
    d = _load(results, "fem_mesh_study.json")
    names = {"tresca": "Prandtl (2+π)c, Tresca, smooth", "mohr_coulomb_phi30": "c·N_c, MC φ = 30°",
             "self_weight_phi30_rough": "½γB·N_γ, MC φ = 30°, rough (N_γ = 14.75)"}
    rows, last = [], None
    for r in d["rows"]:
        case = names.get(r["name"], r["name"]) if r["name"] != last else ""
        last = r["name"]
        rows.append([case, f"{r['mesh_level']}", f"{r['elements']}", f"{r['dofs']}", f"{r['newton_iterations']}",
                     f"{r['seconds']:.1f}", f"{r['cpu_seconds']:.1f}", f"{r['load_average']:.1f}",
                     _signed(100 * r["rel_error"]) + " %"])
    return _table(["case", "mesh level", "elements", "DOFs", "Newton iterations", "seconds", "CPU seconds", "load",
                   "error"], rows)


def fem_verification(results: Path) -> str:
    d = _load(results, "fem_mesh_study.json")
    rows = [[r["name"], f"{r['computed'] / 1e3:.2f} / {r['closed_form'] / 1e3:.2f}", _signed(100 * r["rel_error"]) + " %",
             f"{100 * r['tolerance']:g} %", "yes" if r["passed"] else "**no**", r["termination"], f"{r['elements']}",
             f"{r['newton_iterations']}", f"{r['cpu_seconds']:.1f}"] for r in d["verification"]]
    level = d["verification"][0]["mesh_level"] if d["verification"] else "—"
    skipped = "".join(f"\n\nNot run: `{name}` ({why}).\n" for name, why in d.get("skipped", {}).items())
    return (f"Mesh level {level}.\n\n"
            + _table(["case", "computed / closed form, kPa", "error", "tolerance", "within", "own run ended", "elements",
                      "Newton iterations", "CPU seconds"], rows) + skipped)


def fem_criteria_footing(results: Path) -> str:
    def kpa(x):
        return f"{x / 1e3:.0f}" if x == x else "—"

    out = []
    for path in sorted(results.glob("fem_criteria_footing_*.json")):
        d = json.loads(path.read_text())
        rows = [[r["criterion"], ", ".join(f"{k} = {v:.4g}" for k, v in r["params"].items()),
                 kpa(r["bearing_capacity"]), kpa(r["equivalent_capacity"]),
                 "—" if r["own_over_equivalent_minus_1"] is None else _signed(100 * r["own_over_equivalent_minus_1"]) + " %",
                 r["termination"], f"{r['plane_strain_friction_angle']:.2f}", f"{100 * r['final_settlement_over_B']:.2f}",
                 f"{r['increments']}", f"{r['step_cuts']}", f"{r['newton_iterations']}", f"{r['seconds']:.1f}",
                 f"{r['own_cpu_seconds']:.1f}", "—" if r["check_cpu_seconds"] is None else f"{r['check_cpu_seconds']:.1f}",
                 f"{r['load_average']:.1f}"] for r in d["rows"]]
        out.append(f"`{path.name}`: dilatancy {d['dilatancy']}, mesh level {d['level']}, γ = {d['gamma'] / 1e3:g} kN/m³, "
                   f"surcharge {d['surcharge']:g} Pa, {'rough' if d['rough'] else 'smooth'}; {d['rows'][0]['elements']} "
                   "elements.\n\n"
                   + _table(["criterion", "parameters", "q_u own, kPa", "MC cross-check, kPa", "own/check − 1",
                             "own run ended", "plane-strain φ, °", "s/B at end, %", "increments", "cuts",
                             "Newton iterations", "seconds", "CPU s own run", "CPU s check", "load"], rows))
    return "\n".join(out)


def fem_domain(results: Path) -> str:
    d = _load(results, "feature_costs.json")
    rows = [[f"{r['extent_factor']:g}×", f"{r['length_m']:.1f} × {r['depth_m']:.1f}", f"{r['elements']}",
             f"{r['bearing_capacity_Pa'] / 1e3:.1f}", _signed(r["capacity_change_percent"]) + " %",
             f"{r['seconds']:.1f}", f"{r['seconds_ratio']:.2f}"]
            for r in sorted(d["fem"], key=lambda r: r["extent_factor"])]
    return _table(["extent", "domain, m", "elements", "q_u, kPa", "change", "seconds", "× default"], rows)


# --- robustness ----------------------------------------------------------------------------------

def hard_cases(results: Path) -> str:
    d = _load(results, "hard_cases.json")
    c = d["cases"]
    rows = [
        ["p0 = 10 kPa", c["low"]["outcome"],
         f"mean overlap {100 * c['low']['overlap_mean']:.3f} % of R; CD to ε_q = {c['low']['eps_q']:.3f}"],
        ["p0 = 5 MPa, Y = 800 MPa", c["high_soft"]["outcome"],
         f"mean overlap with the check off {100 * c['high_soft']['unchecked_overlap_mean']:.1f} % of R"],
        ["p0 = 5 MPa, Y = 1e10 Pa", c["high_stiff"]["outcome"],
         f"mean overlap {100 * c['high_stiff']['sample_overlap_mean']:.2f} % after consolidation, "
         f"{100 * c['high_stiff']['path_end_overlap_mean']:.2f} % at the end of CD"],
        ["radii 1:4, friction 0, β_r = 5, damping 0", c["wide"]["outcome"],
         f"dt rotational {_sci(c['wide']['dt_rotational_bound'])} s vs translational "
         f"{_sci(c['wide']['dt_translational_bound'])} s; energy balance error {_sci(c['wide']['dt_0.3_balance_error'], 1)}"],
        ["b = 1", c["b1"]["outcome"], f"b reached {c['b1']['b']:.4f}, {c['b1']['end_reason']}"],
        ["LE, stress control", c["LE"].get("stress_end_reason", "—"),
         f"q/p at the end {c['LE']['stress_q_over_p_end']:.3f} (mixed control: peak {c['LE']['mixed_q_over_p_peak']:.3f})"],
        ["stress target beyond failure", c["stress_failure"]["stress_end_reason"],
         f"last equilibrated q/p {c['stress_failure']['stress_q_over_p_end']:.3f} at ε_q = "
         f"{c['stress_failure']['stress_eps_q']:.4f}"],
        ["damping 0, friction 0 in the sample", c["undamped"]["outcome"], c["undamped"]["message"].split(":")[0]],
    ]
    return (f"N = {d['n_particles']}, seed {d['seed']}, I = {d['inertial_number']:g}.\n\n"
            + _table(["case", "outcome", "measured"], rows))


# --- calibration ---------------------------------------------------------------------------------

#: how each reproduced quantity of a CD curve is shown: label, scale, digits, relative?
CALIBRATION_QUANTITIES = {"peak_q_over_p": ("peak q/p", 1.0, 4, True), "E50": ("E50, MPa", 1e-6, 4, True),
                          "eps_v_at_peak": ("ε_v at the peak, %", 100.0, 3, False),
                          "peak_friction_deg": ("peak φ, °", 1.0, 4, False)}
CALIBRATION_UNITS = {"young": ("Y, MPa", 1e-6), "stiffness_ratio": ("α = k_s/k_n", 1.0),
                     "friction_deg": ("φ_μ, °", 1.0), "rolling_beta": ("β_r", 1.0),
                     "compaction_friction_deg": ("compaction friction, °", 1.0)}


def calibrate_roundtrip(results: Path, name: str = "calibrate_roundtrip.json") -> str:
    d = _load(results, name)
    other = d.get("reproduction_on_other_seeds") or {}
    rows = []
    for curve, values in d["reproduction"].items():
        for key, (label, scale, digits, relative) in CALIBRATION_QUANTITIES.items():
            v, t = values[key], d["truth_reproduction_on_calibration_seed"][curve][key]

            def dev(x):
                return _signed(100 * x, 1) + " %" if relative else _signed(scale * x, 2)

            def verdict(x):
                return f"{dev(x['deviation'])} {'met' if x['met'] else '**not met**'}"

            goal = f"{100 * v['goal']:g} %" if relative else f"{scale * v['goal']:g}"
            rows.append([curve, label, f"{scale * v['lab']:.{digits}g}", f"{scale * v['calibrated']:.{digits}g}",
                         f"±{goal}", verdict(v), verdict(other[curve][key]) if curve in other else "—",
                         dev(t["deviation"])])
    k = len(d.get("calibration_seeds", [d.get("calibration_seed")]))
    table = _table(["curve", "quantity", "lab", "calibrated", "goal", "deviation", "on other seeds",
                    f"the truth on the calibration seed{'s' if k > 1 else ''}"], rows)
    params = []
    for name, (label, scale) in CALIBRATION_UNITS.items():
        post = d["posterior"].get(name)
        spread = (f"{scale * post['mean']:.4g} ± {scale * post['std']:.2g}", f"{scale * post['q05']:.4g}–{scale * post['q95']:.4g}") \
            if post else ("fixed", "")
        params.append([label, f"{scale * d['true'][name]:.4g}", f"{scale * d['calibrated'][name]:.4g}", *spread])
    pairs = ", ".join(f"{a}–{b} ({c:+.2f})" for a, b, c in d["correlated_pairs"]) or "none"
    load = d["load_average_before"][0], d["load_average_after"][0]
    if d.get("paths_run", 1) == 0:
        timing = (f"{d['evaluations']} evaluations, their DEM paths reused from the timed run (`--reuse`; "
                  "the time is in the text below). ")
    else:
        cpu = (f"; {d['cpu_seconds'] / 60:.1f} CPU min, **{d['idle_minutes_estimate']:.1f} min** on "
               f"{d['machine']['cpus']} idle cores" if "cpu_seconds" in d else "")
        timing = (f"{d['evaluations']} evaluations in **{d['seconds'] / 60:.1f} min** (goal ≤ {d['goal_minutes']:g} "
                  f"min: {'met' if d['time_met'] else '**not met**'}; load average {load[0]:.1f} before, "
                  f"{load[1]:.1f} after, {d['machine']['cpus']} cores, {d['workers'] or 'all'} workers{cpu}). ")
    if d.get("target_void_ratio") is not None:
        seeds = (f"lab: the mean of seeds {d['lab_seeds'][0]}–{d['lab_seeds'][-1]}; calibration: the mean of seeds "
                 f"{d['calibration_seeds'][0]}–{d['calibration_seeds'][-1]} per evaluation; every packing prepared at "
                 f"{d['preparation_p0'] * 1e-3:g} kPa to the lab's void ratio {d['target_void_ratio']:g} "
                 f"± {d['void_ratio_tolerance']:g}")
    elif "lab_seeds" in d:
        seeds = (f"lab: the mean of seeds {d['lab_seeds'][0]}–{d['lab_seeds'][-1]}, void ratio {d['lab_void_ratio']:.3f} "
                 f"(the target); calibration: the mean of seeds {d['calibration_seeds'][0]}–{d['calibration_seeds'][-1]} "
                 f"per evaluation, packings expanded at {d['preparation_p0'] * 1e-3:g} kPa")
    else:
        seeds = f"lab seed {d['lab_seed']}, calibration seed {d['calibration_seed']}"
    return (f"N = {d['n_particles']}, {seeds}, I = {d['inertial_number']:g}; " + timing +
            f"Misfit {d['misfit']:.3g}; the true parameters on the calibration seed{'s' if k > 1 else ''} "
            f"{d['truth_misfit_on_calibration_seed']:.3g}; "
            + (f"the calibrated ones on other seeds against their own {d['replicate_misfit']:.3g}"
               if d["replicate_misfit"] is not None else "no replicate seed") + _unseen(d) + ".\n\n" + table + "\n"
            + _table(["parameter", "true", "calibrated", "posterior mean ± std", "5 %–95 %"], params)
            + f"\nCorrelated pairs (|r| > 0.7): {pairs}.\n")


def _unseen(d: dict) -> str:
    """The unseen-seed check of a calibrate_roundtrip result: the calibrated set on seeds the search
    never used, its misfit against the lab curves (or why it failed)."""
    k = len(d.get("calibration_seeds", [1]))
    out = []
    for check in d.get("unseen_seed_check") or []:
        seeds = f"{check['first_seed']}–{check['first_seed'] + k - 1}" if k > 1 else f"{check['first_seed']}"
        out.append(f"; on the unseen seeds {seeds} " + (f"failed ({check['failed']})" if check["failed"] else
                   f"against the lab {check['misfit']:.3g} (void ratio {check['void_ratio']:.4f})"))
    return "".join(out)


def calibrate_scatter(results: Path) -> str:
    d = _load(results, "calibrate_scatter.json")
    rows = []
    for prep, label in (("per_p0", "each p0 its own"), ("shared", "one at the lowest p0")):
        for level, st in d["preparations"][prep].items():
            if prep == "shared" and level == f"{min(d['p0']) * 1e-3:g}kPa":
                continue  # the same samples as per_p0
            cells = [label, level, f"{st['void_ratio']['mean']:.3f} ± {st['void_ratio']['std']:.3f}"]
            for key, (_, scale, _, relative) in CALIBRATION_QUANTITIES.items():
                x = st[key]
                spread = f"{100 * x['std'] / x['mean']:.1f} %" if relative else f"{scale * x['std']:.2f}"
                cells.append(f"{scale * x['mean']:.3g} ± {spread} ({x['r2_void_ratio']:.2f})")
            cells.append(f"{st['pairwise_misfit']:.3g}")
            rows.append(cells)
    head = ["packing", "p0", "void ratio"] + [f"{v[0]} (R² on e)" for v in CALIBRATION_QUANTITIES.values()] \
        + ["misfit between two seeds"]
    cpu = d["cpu_seconds"]
    return (f"N = {d['n_particles']}, seeds {d['seeds'][0]}–{d['seeds'][-1]}, the round trip's true parameters, "
            f"I = {d['inertial_number']:g}; mean ± seed-to-seed standard deviation (relative for q/p and E50), in "
            f"brackets the share of the variance a straight line in the void ratio explains. CPU per sample "
            f"{cpu['sample']:.1f} s, per CD path {cpu['path']:.1f} s ({d['seconds'] / 60:.1f} min for "
            f"{3 * len(d['seeds'])} of them on 2 workers at load {d['load_average_before'][0]:.1f}).\n\n"
            + _table(head, rows))


def calibrate_preparation(results: Path) -> str:
    d = _load(results, "calibrate_preparation.json")
    by = {}
    for row in d["density"]:
        by.setdefault((row["n_particles"], row["compaction_friction_deg"]), []).append(row)
    density = [[str(n), f"{f:g}", ", ".join(f"{r['void_ratio']:.3f}" for r in rows),
                ", ".join(str(r["expansion_steps"]) for r in rows), f"{sum(r['cpu'] for r in rows) / len(rows):.1f}"]
               for (n, f), rows in sorted(by.items())]
    rows = []
    for prep, label in (("default", f"compaction friction {d['true']['compaction_friction_deg']:g}°"),
                        ("target", f"to e = {d['target_void_ratio']:g} ± {d['void_ratio_tolerance']:g}")):
        for level, st in d["preparations"][prep].items():
            cells = [label, level, f"{st['void_ratio']['mean']:.3f} ± {st['void_ratio']['std']:.3f}"]
            for key, (_, scale, _, relative) in CALIBRATION_QUANTITIES.items():
                x = st[key]
                spread = f"{100 * x['std'] / abs(x['mean']):.1f} %" if relative else f"{scale * x['std']:.2f}"
                r2 = "—" if x["r2_void_ratio"] is None else f"{x['r2_void_ratio']:.2f}"
                cells.append(f"{scale * x['mean']:.3g} ± {spread} ({r2})")
            cells += [f"{st['pairwise_misfit']:.3g}", f"{d['cpu_seconds'][prep]['sample']:.1f}"]
            rows.append(cells)
    head = ["preparation at 100 kPa", "p0", "void ratio"] + [f"{v[0]} (R² on e)" for v in CALIBRATION_QUANTITIES.values()] \
        + ["misfit between two seeds", "CPU s per sample (both p0)"]
    load = d["load_average_before"][0]
    return (f"The default preparation at p0 = {d['preparation_p0'] * 1e-3:g} kPa, the round trip's true contact "
            f"parameters: void ratio at p0 per seed ({', '.join(map(str, sorted({r['seed'] for r in d['density']})))}) "
            f"and the radius expansion's steps.\n\n"
            + _table(["N", "compaction friction, °", "void ratio at p0", "expansion steps", "CPU s per sample"], density)
            + f"\nN = {d['n_particles']}, seeds {d['seeds'][0]}–{d['seeds'][-1]}, CD at I = {d['inertial_number']:g}, "
            f"every packing prepared at {d['preparation_p0'] * 1e-3:g} kPa and consolidated to each p0; mean ± "
            f"seed-to-seed standard deviation (relative for q/p and E50), in brackets the share of the variance a "
            f"straight line in the void ratio explains; {d['seconds'] / 60:.1f} min for all at load {load:.1f} "
            f"(2 cores, 2 workers).\n\n" + _table(head, rows))


def calibrate_vs_grainlearning(results: Path) -> str:
    d = _load(results, "calibrate_vs_grainlearning.json")
    ours, theirs = d["surrogate"], d["grainlearning"]
    rows = [[name, f"{t:.4g}", f"{ours['best'][i]:.4g}",
             f"{theirs['best'][i]:.4g}" if "best" in theirs else "skipped"]
            for i, (name, t) in enumerate(zip(d["parameters"], d["true"]))]
    rows.append(["evaluations", "", f"{ours['evaluations']}", f"{theirs.get('evaluations', '—')}"])
    return _table(["parameter", "true", "surrogate (pipeline.calibration_search)", "GrainLearning iterative Bayesian filter"],
                  rows)



# --- the failure-state estimators --------------------------------------------------------------

def failure_estimator(results: Path) -> str:
    d = _load(results, "failure_estimator.json")
    out = []
    for fidelity, f in d["fidelities"].items():
        s = f["summary"]
        paths = list(s["raw"])
        rows = [[name] + [f"{r[p]['mean']:.2f} ± {r[p]['seed_std']:.2f} ({_signed(r[p]['shift_from_raw'])})"
                          for p in paths] for name, r in s.items()]
        out.append(f"**{fidelity}**, K = {d['seeds']} samples: peak φ in degrees, mean ± seed-to-seed standard "
                   "deviation (shift of the mean from `raw`)\n\n" + _table(["estimator", *paths], rows))
    return "\n".join(out)



#: the expected error a ``fine`` preset must reach: bias + seed-to-seed std/√K, degrees
FINE_GOAL_DEG = 0.5


def fine_preset_cost(results: Path) -> str:
    """How many samples K each measured setting needs for a FINE_GOAL_DEG expected error, and the
    cost of the three study paths on K samples: from the six-sample failure-estimator runs (raw
    peak) and the speed-against-error reference."""
    study = _load(results, "speed_vs_error.json")
    six = _load(results, "failure_estimator.json")
    ref = study["reference"]
    default = next(r for r in study["table"] if r["setting"] == ref["setting"] | {"n_particles": 2000,
                                                                                  "inertial_number": 1e-3})
    paths = list(ref["phi_peak_deg"])
    raw = six["fidelities"]["default"]["summary"]["raw"]
    candidates = [
        (f"N = 2000, I = 1e-3 (default; {six['seeds']} samples)",
         {p: (raw[p]["mean"] - ref["phi_peak_deg"][p]["mean"], raw[p]["seed_std"]) for p in paths},
         default["seconds"] / default["n_seeds"]),
        (f"N = {ref['setting']['n_particles']}, I = {ref['setting']['inertial_number']:g} (reference; "
         f"{ref['seeds']} samples)", {p: (0.0, ref["phi_peak_deg"][p]["seed_std"]) for p in paths},
         ref["seconds"] / ref["seeds"]),
    ]
    rows = []
    for label, by_path, seconds in candidates:
        need = {p: math.ceil((s / (FINE_GOAL_DEG - abs(b))) ** 2) if abs(b) < FINE_GOAL_DEG else None
                for p, (b, s) in by_path.items()}
        k = None if None in need.values() else max(need.values())
        rows.append([label] + [f"{_signed(b)} / {s:.2f} / {need[p] or '—'}" for p, (b, s) in by_path.items()]
                    + [str(k or "—"), f"{seconds:.0f}", f"{k * seconds / 60:.0f}" if k else "—"])
    return _table(["setting", *(f"{p}: bias / std / K" for p in paths), "K", "s per sample (3 paths)",
                   "min for K samples (3 paths)"], rows)


#: the pipeline's wall-time goals (s, 2 cores): targets to compare with, not results
PIPELINE_GOALS = {("default", "warm"): 150.0, ("quick", "warm"): 30.0}


def pipeline_time(results: Path) -> str:
    """``pipeline all`` as a user runs it, per fidelity and Numba cache state, with its stages."""
    d = _load(results, "pipeline_time.json")
    stages = list(dict.fromkeys(s for row in d["runs"] for s in row["stages"]))
    rows = []
    for row in d["runs"]:
        goal = PIPELINE_GOALS.get((row["fidelity"], row["cache"]))
        verdict = "" if goal is None else f"≤ {goal:g} s {'met' if row['seconds'] <= goal else '**not met**'}"
        rows.append([row["fidelity"], row["cache"], f"{row['seconds']:.1f}", f"{row['load_average_before'][0]:.1f}",
                     *(f"{row['stages'][s]:g}" if s in row["stages"] else "" for s in stages), verdict])
    return _table(["fidelity", "Numba cache", "wall s", "load before", *(f"{s} s" for s in stages), "goal"], rows)

def pipeline_time_breakdown(results: Path) -> str:
    """Where one warm ``pipeline all`` spends its CPU time (``pipeline_time --breakdown``)."""
    d = _load(results, "pipeline_time_breakdown.json")
    parts, total = d["replay"]["parts"], d["replay"]["total"]
    rows = [[label, f"{seconds:.1f}", f"{100 * seconds / total:.0f} %"]
            for label, seconds in sorted(parts.items(), key=lambda kv: -kv[1])]
    rest = total - sum(parts.values())
    rows.append(["the rest (hashing, logging, datasets assembled, FEM results in this process)", f"{rest:.1f}",
                 f"{100 * rest / total:.0f} %"])
    rows.append(["**all, in one process**", f"**{total:.1f}**", "100 %"])
    start = d["worker_start"]
    runs = [[r["tree"], f"{r['seconds']:.1f}", f"{r['cpu_seconds']:.1f}", f"{r['load_average_before'][0]:.1f}"]
            for r in d["runs"]]
    return (f"`--fidelity {d['fidelity']}`, warm cache, the workers' tasks run in the measuring process one "
            "after another (CPU seconds):\n\n" + _table(["part", "CPU s", "share"], rows)
            + f"\nA worker's start-up, in a fresh interpreter: {start['start_up_cpu_s']:.1f} CPU s before its first "
            f"path's own work ({start['import_cpu_s']:.1f} s of imports, {start['kernel_load_cpu_s']:.1f} s to load the "
            "path's kernels from the cache).\n\n"
            f"The command itself ({d['workers']} workers; `baseline` is the package before one worker pool served "
            "every stage):\n\n" + _table(["tree", "wall s", "CPU s (with the workers)", "load before"], runs))


# --- provenance ----------------------------------------------------------------------------------

_JSON_NAME = re.compile(r"\b[\w.-]+\.json\b")

#: the keys under which a result file records the load average at its start (1 minute first)
LOAD_KEYS = ("load_average", "load_average_before")


def recorded_provenance(d) -> tuple[list[str], list[float], list[str]]:
    """The commits, 1-minute load averages at the start and UTC dates recorded anywhere in one
    result file (a file of several runs records one of each per run)."""
    commits, loads, dates = [], [], []

    def walk(x):
        if isinstance(x, dict):
            for key, value in x.items():
                if key == "commit" and isinstance(value, str):
                    commits.append(value)
                elif key in LOAD_KEYS and value is not None:
                    loads.append(float(value[0] if isinstance(value, list) else value))
                elif key == "date_utc" and isinstance(value, str):
                    dates.append(value[:10])
                else:
                    walk(value)
        elif isinstance(x, list):
            for value in x:
                walk(value)

    walk(d)
    return list(dict.fromkeys(commits)), loads, list(dict.fromkeys(dates))


def provenance(results: Path, names: list[str]) -> str:
    """Where each result file was measured, from what the file itself records."""
    rows = []
    for name in names:
        commits, loads, dates = recorded_provenance(json.loads((results / name).read_text()))
        shown = ", ".join(f"`{c}`" for c in commits[:3]) + (f" and {len(commits) - 3} more" if len(commits) > 3 else "")
        load = "—" if not loads else (f"{min(loads):.1f}" if round(min(loads), 1) == round(max(loads), 1)
                                      else f"{min(loads):.1f}–{max(loads):.1f}")
        rows.append([f"`{name}`", shown or "not recorded", load, ", ".join(dates) or "—"])
    return ("Where the figures of this page were measured, as their result files record it (two cores shared "
            "with other work; a file of several runs gives the range of their loads).\n\n"
            + _table(["result file", "commit", "1-minute load average at a run's start", "date (UTC)"], rows))


TABLES = {
    "dem_throughput": dem_throughput, "dem_step_profile": dem_step_profile, "dem_compile": dem_compile,
    "cd_path_vs_yade": cd_path_vs_yade, "apparatus_paths": apparatus_paths,
    "criteria_evaluation": criteria_evaluation, "speed_vs_error": speed_vs_error, "feature_costs": feature_costs,
    "feature_costs_seed2": feature_costs_seed2, "apparatus_rate": apparatus_rate, "fem_mesh_study": fem_mesh_study,
    "fem_verification": fem_verification,
    "fem_criteria_footing": fem_criteria_footing, "fem_domain": fem_domain, "hard_cases": hard_cases,
    "calibrate_roundtrip": calibrate_roundtrip, "calibrate_vs_grainlearning": calibrate_vs_grainlearning,
    "failure_estimator": failure_estimator, "fine_preset_cost": fine_preset_cost,
    "calibrate_scatter": calibrate_scatter, "calibrate_preparation": calibrate_preparation,
    "pipeline_time": pipeline_time, "pipeline_time_breakdown": pipeline_time_breakdown, "provenance": provenance,
    "calibrate_roundtrip_one_seed": lambda results: calibrate_roundtrip(results, "calibrate_roundtrip_one_seed.json"),
    "calibrate_roundtrip_misfit_term":
        lambda results: calibrate_roundtrip(results, "calibrate_roundtrip_misfit_term.json"),
    "calibrate_roundtrip_without_fma":
        lambda results: calibrate_roundtrip(results, "calibrate_roundtrip_without_fma.json"),
}


def render(text: str, results: Path = RESULTS, source: str = "<text>") -> str:
    """``text`` with every marked table rewritten from ``results``; its ``provenance`` block
    lists the result files the other blocks read and the page names."""
    def block(match):
        name = match["name"]
        if name == "provenance":
            return match.group(0)
        if name not in TABLES:
            raise KeyError(f"{source}: no renderer for table {name!r}; known: {', '.join(TABLES)}")
        return match.group(1) + TABLES[name](results) + match.group(4)

    _read.clear()
    text = _BLOCK.sub(block, text)
    others = _BLOCK.sub(lambda m: "" if m["name"] == "provenance" else m.group(0), text)
    named = _read | {n for n in _JSON_NAME.findall(others) if (results / n).exists()}
    return _BLOCK.sub(lambda m: m.group(1) + provenance(results, sorted(named)) + m.group(4)
                      if m["name"] == "provenance" else m.group(0), text)


def stale(docs: Path = DOCS, results: Path = RESULTS) -> list[Path]:
    """The docs files whose generated tables differ from what ``results`` gives."""
    return [f for f in sorted(docs.glob("*.md")) if render(f.read_text(), results, str(f)) != f.read_text()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only list the stale files (exit 1 if any)")
    parser.add_argument("--docs", type=Path, default=DOCS)
    parser.add_argument("--results", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    out_of_date = stale(args.docs, args.results)
    if args.check:
        for f in out_of_date:
            print(f"stale: {f} (run python -m benchmarks.docs)")
        return 1 if out_of_date else 0
    for f in out_of_date:
        f.write_text(render(f.read_text(), args.results, str(f)))
        print(f"rewrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
