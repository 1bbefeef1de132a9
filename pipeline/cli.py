"""The ``pipeline`` command: a thin shell over :mod:`pipeline.config` and the stage functions.

Exit status: 0 done; 2 bad input (one line on stderr naming the file or option and the problem),
a refused change (an imported sample), a run directory in use by another command, or one that
cannot be written (read-only, full); 1 a run that failed for another reason, with a one-line cause.
"""
from __future__ import annotations

import argparse
import errno
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from criteria.errors import CriteriaFileError, FailurePointsError
from criteria.export import read_criteria_json
from criteria.points import read_points
from dem.sample_io import SampleFileError, read_packing
from pipeline import compose, messages
from pipeline import config as cfg
from pipeline import fidelity, stages
from pipeline.lock import RunLocked, run_lock
from pipeline.record import Change, RunRecord, apply_changes
from pipeline.run_dir import RunDirectory

EXIT_BAD_INPUT = 2
#: the errors of a run directory that cannot be written: read-only, not permitted, full, over quota or size limit
WRITE_ERRNOS = (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EFBIG)

STAGES = ("sample", "meridian", "deviatoric", "fit", "fem", "report")
DEFAULT_MATERIAL = "chende"
FIDELITIES = ("quick", "default", "fine")


@dataclass(frozen=True)
class Override:
    """A command-line option that sets one field of one section."""

    option: str
    section: str
    field: str
    parse: Callable = float
    help: str = ""


def _float_list(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(",") if v.strip())


def _name_list(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _dilatancy(text: str):
    return text if text in ("associated", "dem") else float(text)


#: Options every stage accepts that set a configuration field.
COMMON_OVERRIDES = (
    Override("--n-particles", "sample", "n_particles", int, "number of particles"),
    Override("--seed", "sample", "seed", int, "random seed of the sample"),
    Override("--seeds", "replicates", "seeds", int,
             "independent samples (seeds SEED, SEED+1, ...): every path runs on each, the fit pools them; "
             "K times the cost, about sqrt(K) times less sample-to-sample scatter"),
)
SAMPLE_OVERRIDES = (Override("--p0", "sample", "p0", float, "consolidation stress, Pa"),)
PATH_OVERRIDES = (
    Override("--control", "loading", "control", str, "stress or mixed"),
    Override("--strain-rate", "loading", "strain_rate", float, "driving strain rate, 1/s"),
    Override("--inertial-number", "loading", "inertial_number", float, "inertial number of the loading"),
    Override("--damping", "loading", "damping", float, "local non-viscous damping coefficient"),
    Override("--dt-safety", "loading", "dt_safety", float, "fraction of the critical timestep"),
)
FIT_OVERRIDES = (Override("--criterion", "fit", "chosen", str, "criterion handed to FEM (MC, DP, UST, VE, LD, MN)"),)
FEM_OVERRIDES = (
    Override("--width", "fem", "width", float, "footing width B, m"),
    Override("--gamma", "fem", "gamma", float, "soil unit weight, N/m^3"),
    Override("--surcharge", "fem", "surcharge", float, "surcharge beside the footing, Pa"),
    Override("--dilatancy", "fem", "dilatancy", _dilatancy, "dilatancy angle in degrees, 'associated' or 'dem'"),
    Override("--mesh-level", "fem", "mesh_level", int, "mesh refinement level"),
    Override("--young", "fem", "young", float, "soil Young's modulus E, Pa (instead of criteria.json's elastic.E)"),
    Override("--poisson", "fem", "poisson", float, "soil Poisson's ratio (instead of criteria.json's elastic.nu)"),
)
OVERRIDES_BY_STAGE = {
    "validate": SAMPLE_OVERRIDES + PATH_OVERRIDES + FEM_OVERRIDES,
    "sample": SAMPLE_OVERRIDES,
    "meridian": PATH_OVERRIDES,
    "deviatoric": PATH_OVERRIDES,
    "fit": (),
    "fem": FEM_OVERRIDES,
    "report": (),
    "all": SAMPLE_OVERRIDES + PATH_OVERRIDES + FEM_OVERRIDES,
    "calibrate": PATH_OVERRIDES,
    "status": SAMPLE_OVERRIDES + PATH_OVERRIDES + FEM_OVERRIDES,
}


#: Pairs of options that contradict each other.
CONFLICTS = (("--strain-rate", "--inertial-number"), ("--packing", "--n-particles"), ("--packing", "--seed"),
             ("--scheduler", "--workers"), ("--verify", "--criterion"))


def _dest_of(option: str) -> str:
    for o in COMMON_OVERRIDES + SAMPLE_OVERRIDES + PATH_OVERRIDES + FIT_OVERRIDES + FEM_OVERRIDES:
        if o.option == option:
            return _dest(o)
    return option.lstrip("-").replace("-", "_")


class CliError(ValueError):
    """Bad command-line input: printed as one line, exit status 2."""


#: Errors that are bad input wherever they are raised: one line, exit 2, nothing written.
BAD_INPUT = (cfg.ConfigError, CliError, FailurePointsError, CriteriaFileError, SampleFileError, RunLocked,
             compose.Refused)


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one line and exit status 2, like every other bad input."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"error: {message} (see {self.prog} --help)\n")


def _given(args, option) -> bool:
    # --criterion is a file for fem and a criterion name for fit: either counts.
    dests = ("criterion_file", "o_fit_chosen") if option == "--criterion" else (_dest_of(option),)
    return any(getattr(args, d, None) not in (None, False) for d in dests)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pipeline",
        description="Numerical true-triaxial apparatus: DEM sample -> stress paths -> strength criteria -> FEM footing.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    helps = {
        "validate": "check a material file and print the resolved configuration",
        "sample": "build and consolidate the DEM sample (sample.nc)",
        "meridian": "load the sample along the meridian paths (meridian.nc)",
        "deviatoric": "load the sample along the constant-p deviatoric paths (deviatoric.nc)",
        "fit": "fit the strength criteria to the failure states (criteria.nc, criteria.json)",
        "fem": "strip-footing analysis with the chosen criterion, MC and DP (footing.nc, footing.vtu)",
        "report": "figures, tables and report.md / report.html",
        "all": "run every stage that is not up to date",
        "calibrate": "estimate the contact parameters and the sample density from the material's [lab] CD "
                     "curves (calibrated.toml, calibration_search.nc, calibration.md); resumes a killed run",
        "status": "list each stage of a run directory: done, stale or missing, and why",
    }
    for name, text in helps.items():
        p = sub.add_parser(name, help=text, description=text)
        _add_common(p)
        for o in OVERRIDES_BY_STAGE[name]:
            p.add_argument(o.option, dest=_dest(o), default=None, metavar=_metavar(o), help=o.help)
        if name in ("meridian", "all"):
            p.add_argument("--paths", default=None, help="meridian paths, e.g. CD,CMS,LE,AE,LC")
        if name in ("deviatoric", "all"):
            p.add_argument("--b", default=None, help="b values of the deviatoric paths, e.g. 0,0.2,0.4,0.6,0.8,1")
        if name in ("meridian", "deviatoric", "all", "validate"):
            p.add_argument("--max-shear-strain", dest="max_shear_strain", default=None,
                           help="shear-strain limit of the paths (sets the limit of the stage's family)")
        if name not in ("validate", "status", "calibrate"):
            p.add_argument("--packing", default=None,
                           help="import a packing: text file of 'x y z r' rows in m (kept in the run directory: "
                                "later commands use it)")
            p.add_argument("--force", action="append", default=[], choices=stages.STAGE_ORDER, metavar="STAGE",
                           help="rerun this stage even if up to date (repeatable); --force sample replaces an "
                                "imported sample")
        if name == "fit":
            p.add_argument("--points", default=None,
                           help="CSV of failure points (sigma_1,sigma_2,sigma_3 or p,q,theta_deg), Pa")
            p.add_argument("--criterion", dest="o_fit_chosen", default=None,
                           help="criterion handed to FEM (MC, DP, UST, VE, LD, MN)")
        if name in ("fem", "all"):
            rough = p.add_mutually_exclusive_group()
            rough.add_argument("--rough", dest="rough", action="store_const", const=True, default=None,
                               help="rough footing base")
            rough.add_argument("--smooth", dest="rough", action="store_const", const=False, help="smooth footing base")
        if name == "fem":
            p.add_argument("--criterion", dest="criterion_file", default=None,
                           help="criterion JSON file (criteria.json format) instead of the run's own")
            p.add_argument("--verify", action="store_true", help="run the verification cases (verification.json)")
        if name == "calibrate":
            p.add_argument("--force", action="store_const", const=["calibrate"], default=[],
                           help="search again even if up to date (stored DEM evaluations are still reused)")
    return parser


def _metavar(o: Override) -> str:
    return o.option.lstrip("-").upper().replace("-", "_")


def _dest(o: Override) -> str:
    return f"o_{o.section}_{o.field}"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--material", default=None,
                   help="material name (workflows/materials/NAME.toml) or a .toml path (default: the run "
                        "directory's own copy, else chende)")
    p.add_argument("--out", default=None, help="run directory (default runs/<material>/)")
    p.add_argument("--fidelity", default=None, choices=FIDELITIES,
                   help="speed/accuracy preset (default: the run directory's, else default)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, help="address of a Dask distributed scheduler")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    for o in COMMON_OVERRIDES:
        p.add_argument(o.option, dest=_dest(o), default=None, metavar=_metavar(o), help=o.help)


def given_changes(args: argparse.Namespace) -> list[Change]:
    """The configuration fields set by the options on the command line, each with its option."""
    for a, b in CONFLICTS:
        if _given(args, a) and _given(args, b):
            raise CliError(f"{a} and {b}: give one of them, not both")
    changes = []
    for o in COMMON_OVERRIDES + OVERRIDES_BY_STAGE[args.command] + FIT_OVERRIDES:
        text = getattr(args, _dest(o), None)
        if text is None:
            continue
        try:
            value = o.parse(text)
        except ValueError:
            raise CliError(f"{o.option}: cannot read {text!r} as {o.parse.__name__}") from None
        changes.append(Change(o.option, o.section, o.field, value))
        # The loading rate is either a strain rate or an inertial number: one replaces the other.
        if o.field == "strain_rate":
            changes.append(Change(o.option, "loading", "inertial_number", None))
        elif o.field == "inertial_number":
            changes.append(Change(o.option, "loading", "strain_rate", None))
    if getattr(args, "paths", None) is not None:
        changes.append(Change("--paths", "paths", "meridian", _name_list(args.paths)))
    if getattr(args, "b", None) is not None:
        try:
            bs = _float_list(args.b)
        except ValueError:
            raise CliError(f"--b: cannot read {args.b!r} as comma-separated numbers") from None
        changes.append(Change("--b", "paths", "deviatoric_b", bs))
    if getattr(args, "max_shear_strain", None) is not None:
        try:
            limit = float(args.max_shear_strain)
        except ValueError:
            raise CliError(f"--max-shear-strain: cannot read {args.max_shear_strain!r} as a number") from None
        families = {"meridian": ("meridian",), "deviatoric": ("deviatoric",)}.get(args.command, ("meridian", "deviatoric"))
        changes += [Change("--max-shear-strain", "loading", f"max_shear_strain_{f}", limit) for f in families]
    if getattr(args, "rough", None) is not None:
        changes.append(Change("--rough" if args.rough else "--smooth", "fem", "rough", args.rough))
    return changes


def _material(args, record: RunRecord | None) -> tuple[str, str]:
    """(text, source) of the material: ``--material``, else the run directory's copy, else chende."""
    recorded = record.material_text() if record is not None and args.material is None else None
    if recorded is not None:
        return recorded
    path = cfg.resolve_material(args.material or DEFAULT_MATERIAL)
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except (OSError, UnicodeDecodeError) as err:
        raise cfg.ConfigError(f"{path}: cannot read: {err}") from None


def _fidelity(args, record: RunRecord | None) -> str:
    return args.fidelity or (record.fidelity if record is not None else None) or "default"


def resolve_config(args: argparse.Namespace, record: RunRecord | None = None) -> cfg.RunConfig:
    """The effective configuration: the material file and preset (given, else the run directory's),
    the options the run directory recorded, then the options given now (each validated)."""
    changes = given_changes(args)
    text, source = _material(args, record)
    config = fidelity.apply(cfg.load_text(text, source), _fidelity(args, record))
    if record is not None:
        config = apply_changes(config, record.changes())
    try:
        return apply_changes(config, changes)
    except cfg.ConfigError as err:
        raise CliError(str(err)) from None


def run_directory(args: argparse.Namespace) -> Path:
    """``--out``, else ``runs/<material name>``."""
    if args.out:
        return Path(args.out)
    text, source = _material(args, None)
    return Path("runs") / cfg.loads(text, source=source).material.name


def cmd_validate(args, config: cfg.RunConfig) -> int:
    paths = ", ".join(p.name for p in config.paths.paths())
    print(f"{config.source}: valid")
    print(f"  material   {config.material.name}: {config.material.description}")
    c = config.contact
    print(f"  contact    Y = {c.young:.4g} Pa, alpha = {c.stiffness_ratio:g}, phi = {c.friction_deg:g} deg, "
          f"beta_r = {c.rolling_beta:g}, density = {c.density:g} kg/m^3")
    seeds = config.replicates.seeds
    print(f"  sample     {config.sample.n_particles} particles, radii {config.sizes.r_min:g}-{config.sizes.r_max:g} m, "
          f"p0 = {config.sample.p0:.4g} Pa, "
          + (f"seed {config.sample.seed}" if seeds == 1 else
             f"{seeds} samples, seeds {config.sample.seed}-{config.sample.seed + seeds - 1}"))
    rate = (f"strain rate {config.loading.strain_rate:g} 1/s" if config.loading.strain_rate is not None
            else f"inertial number {config.loading.inertial_number:g}")
    print(f"  loading    {config.loading.control} control, {rate}")
    print(f"  paths      {paths}")
    print(f"  output     {run_directory(args)}")
    return 0


def _existing(option: str, value: str | None) -> Path | None:
    if value is None:
        return None
    path = Path(value)
    if not path.is_file():
        raise CliError(f"{option}: no such file: {value}")
    return path


def _inputs(args, record: RunRecord) -> dict[str, Path | None]:
    """The input files by kind: given now (checked), else the run directory's copies."""
    given = {"packing": _existing("--packing", getattr(args, "packing", None)),
             "points": _existing("--points", getattr(args, "points", None)),
             "criterion": _existing("--criterion", getattr(args, "criterion_file", None))}
    if given["packing"] is not None:
        read_packing(given["packing"])  # a bad packing stops here, before anything is written
    return {kind: path if path is not None else record.input_file(kind) for kind, path in given.items()}


def _options(args, out: Path, inputs: dict) -> stages.RunOptions:
    return stages.RunOptions(out=out, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet,
                             force=frozenset(getattr(args, "force", ()) or ()), packing=inputs["packing"],
                             points=inputs["points"], criterion_file=inputs["criterion"])


def run_stage(args) -> int:
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers: must be >= 1, got {args.workers}")
    out = run_directory(args)
    _effective(args, RunRecord.load(out))  # bad input stops here, before the run directory is touched
    with run_lock(out) as killed_holder:
        record = RunRecord.load(out)  # again: another command may have finished in between
        config, inputs = _effective(args, record)
        before = RunDirectory(*_effective_directory(_bare(args), record, out))
        after = RunDirectory(config, _options(args, out, inputs))
        plan = compose.plan(args.command, record, before, after, given_changes(args),
                            verify=bool(getattr(args, "verify", False)),
                            source_option="--material" if args.material else "--fidelity" if args.fidelity else None)
        saved = record.snapshot()
        run = None
        try:
            _record_command(args, record)
            run = stages.Run(config, _options(args, out, inputs))
            if killed_holder is not None:
                run.log.info(messages.lock_taken_over(killed_holder))
            for line in plan.notices:
                run.log.info(line)
            if args.command == "all":
                run.all()
            elif args.command == "fem" and args.verify:
                run.verify()
            else:
                run.run(args.command)
        except BAD_INPUT:
            record.restore(saved)  # bad input found by a stage: the run directory is as it was
            raise
        except BaseException:
            if run is not None:
                try:  # what finished before the failure is recorded, if the directory still takes it
                    compose.record_stages(record, run.dir, args.command)
                except OSError:
                    pass
            raise
        finally:
            if run is not None:
                run.close()
        compose.record_stages(record, run.dir, args.command)
    return 0


def _effective(args, record: RunRecord) -> tuple[cfg.RunConfig, dict]:
    """The configuration and input files of this command in a directory with ``record``, checked."""
    config = resolve_config(args, record)
    inputs = _inputs(args, record)
    if inputs["packing"] is not None and config.replicates.seeds > 1:
        raise CliError(f"--packing: an imported packing is one sample; give --seeds 1 with it, "
                       f"not {config.replicates.seeds}")
    if getattr(args, "points", None):
        read_points(inputs["points"])
    if getattr(args, "criterion_file", None):
        read_criteria_json(inputs["criterion"])
    return config, inputs


def _effective_directory(args, record: RunRecord, out: Path):
    config, inputs = _effective(args, record)
    return config, _options(args, out, inputs)


def _record_command(args, record: RunRecord) -> None:
    """Record what this command was given (material, preset, options, copies of its input files;
    this command reads the files as given, so that its messages name them, later ones the copies)."""
    text, source = _material(args, record)
    record.set_material(text, source)
    record.data["fidelity"] = _fidelity(args, record)
    record.add_changes(args.command, given_changes(args))
    given = {"packing": getattr(args, "packing", None), "points": getattr(args, "points", None),
             "criterion": getattr(args, "criterion_file", None)}
    for kind, path in given.items():
        if path is not None:
            record.set_input(kind, Path(path).resolve())
    record.save()


def _bare(args) -> argparse.Namespace:
    """``args`` without the options that change the configuration: what the run directory had."""
    bare = argparse.Namespace(**vars(args))
    for key in vars(bare):
        if key.startswith("o_") or key in ("paths", "b", "max_shear_strain", "rough", "material", "fidelity",
                                           "packing", "points", "criterion_file"):
            setattr(bare, key, None)
    return bare


def cmd_status(args) -> int:
    out = run_directory(args)
    if not out.is_dir():
        raise CliError(f"--out: no run directory {out}")
    record = RunRecord.load(out)
    d = RunDirectory(resolve_config(args, record), _options(args, out, _inputs(args, record)))
    for line in compose.status_lines(record, d):
        print(line)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    out = None
    try:
        if args.command == "validate":
            return cmd_validate(args, resolve_config(args))
        if args.command == "status":
            return cmd_status(args)
        out = run_directory(args)
        return run_stage(args)
    except BAD_INPUT as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted: finished outputs are kept; run the same command again to resume", file=sys.stderr)
        return 130
    except OSError as err:
        if err.errno not in WRITE_ERRNOS:
            return _failed(out, err)
        where = f" {err.filename}" if err.filename else ""
        print(f"error: --out {out}: cannot write{where}: {os.strerror(err.errno)}; nothing is half-written "
              f"(outputs are complete or absent)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as err:  # a failed run: one line here, the traceback in the log
        return _failed(out, err)


def _failed(out: Path | None, err: Exception) -> int:
    import traceback

    detail = ""
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            with open(out / "pipeline.log", "a") as f:
                f.write(traceback.format_exc())
            detail = f" (details in {out / 'pipeline.log'})"
        except OSError:  # the run directory cannot take the traceback: the one line must do
            pass
    bad_input = isinstance(err, ValueError)
    print(f"error: {err}{detail}", file=sys.stderr)
    return EXIT_BAD_INPUT if bad_input else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
