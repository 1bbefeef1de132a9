"""The run configuration: a material file (TOML) loaded into frozen, validated dataclasses.

A material file has one table per section; each section is the parameter dataclass of the package
that uses it, so the file schema and the engine parameters are one and the same declaration:

================  ======================================  ============================================
section           dataclass                               used by
================  ======================================  ============================================
``[contact]``     :class:`dem.params.ContactLaw`          DEM engine
``[sizes]``       :class:`dem.params.SizeDistribution`    sample generation
``[sample]``      :class:`dem.params.SampleSettings`      sample stage
``[paths]``       :class:`dem.params.PathSet`             meridian, deviatoric
``[loading]``     :class:`dem.params.LoadingSettings`     meridian, deviatoric
``[fit]``         :class:`criteria.settings.FitSettings`  fit stage
``[fem]``         :class:`fem.settings.FootingSettings`   fem stage
``[lab]``         :class:`LabData`                        report (optional)
``[replicates]``  :class:`Replicates`                     samples and paths: how many seeds (optional)
``[calibrate]``   :class:`~pipeline.calibration_settings  ``pipeline calibrate``: prior box, budget
                  .CalibrateSettings`                     (optional)
================  ======================================  ============================================

plus ``[material]`` with ``name`` and ``description``. Types are checked from the dataclass
annotations, unknown keys are errors, and every problem is raised as :class:`ConfigError` with one
line naming the file, the key and what is wrong.
"""
from __future__ import annotations

import csv
import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from criteria.settings import FitSettings
from dem.params import ContactLaw, LoadingSettings, PathSet, PathSpec, SampleSettings, SizeDistribution
from fem.settings import FootingSettings
from pipeline.calibration_settings import CalibrateSettings

MATERIALS_DIR = Path(__file__).resolve().parent.parent / "workflows" / "materials"


class ConfigError(ValueError):
    """A problem with a material file or an option: one line naming where and what."""


@dataclass(frozen=True, kw_only=True)
class LabCurve:
    """A laboratory drained triaxial curve to overlay on the calibration check."""

    p0: float  #: Pa, confining stress of the test
    file: str  #: CSV with columns eps_a,q,eps_v (q in Pa), relative to the material file

    def __post_init__(self):
        if not (math.isfinite(self.p0) and self.p0 > 0):
            raise ValueError(f"p0: must be a positive stress in Pa, got {self.p0!r}")
        if not self.file:
            raise ValueError("file: must name a CSV file")


@dataclass(frozen=True, kw_only=True)
class LabData:
    """Optional laboratory data of the material."""

    cd_curves: tuple[LabCurve, ...] = ()  #: drained triaxial compression curves
    #: -, void ratio of the specimens after consolidation to the lowest curve's p0; ``pipeline
    #: calibrate`` prepares its samples to it ([sample] target_void_ratio)
    void_ratio: float | None = None

    def __post_init__(self):
        if self.void_ratio is not None and not (math.isfinite(self.void_ratio) and 0 < self.void_ratio < 5):
            raise ValueError(f"void_ratio: must be a void ratio in (0, 5) or absent, got {self.void_ratio!r}")


@dataclass(frozen=True, kw_only=True)
class Replicates:
    """Independent samples of one run: every path is run on each, and the fit pools their failure states.

    One DEM sample's peak friction angle scatters from seed to seed (0.5–1.2° at 4000 particles,
    several degrees at 500; docs/fidelity.md, speed against error); the mean of ``seeds`` samples scatters
    √seeds times less. The samples use the seeds ``sample.seed``, ``sample.seed + 1``, …
    """

    seeds: int = 1  #: -, number of independently generated and consolidated samples (>= 1)

    def __post_init__(self):
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ValueError(f"seeds: must be an integer >= 1, got {self.seeds!r}")


@dataclass(frozen=True, kw_only=True)
class MaterialInfo:
    name: str  #: short name, used for the default output folder
    description: str = ""  #: free text

    def __post_init__(self):
        if not self.name or not self.name.replace("-", "").replace("_", "").isalnum():
            raise ValueError(f"name: must be a short name of letters, digits, '-' or '_', got {self.name!r}")


#: Section name -> dataclass, in file order. ``[lab]`` may be omitted.
SECTIONS: dict[str, type] = {
    "material": MaterialInfo,
    "contact": ContactLaw,
    "sizes": SizeDistribution,
    "sample": SampleSettings,
    "paths": PathSet,
    "loading": LoadingSettings,
    "fit": FitSettings,
    "fem": FootingSettings,
    "lab": LabData,
    "replicates": Replicates,
    "calibrate": CalibrateSettings,
}
OPTIONAL_SECTIONS = ("lab", "replicates", "calibrate")


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything one run needs, as loaded from a material file plus command-line overrides."""

    source: str  #: the material file it came from
    material: MaterialInfo
    contact: ContactLaw
    sizes: SizeDistribution
    sample: SampleSettings
    paths: PathSet
    loading: LoadingSettings
    fit: FitSettings
    fem: FootingSettings
    lab: LabData = LabData()
    replicates: Replicates = Replicates()
    calibrate: CalibrateSettings = CalibrateSettings()

    def to_dict(self) -> dict:
        """The configuration as plain TOML-able data (``None`` values left out)."""
        return {name: _to_plain(getattr(self, name)) for name in SECTIONS}

    def replace(self, section: str, **changes) -> "RunConfig":
        """A copy with fields of one section changed, validated again."""
        current = getattr(self, section)
        try:
            updated = dataclasses.replace(current, **changes)
        except ValueError as err:
            raise ConfigError(f"{self.source}: [{section}] {err}") from None
        return dataclasses.replace(self, **{section: updated})


def resolve_material(name_or_path: str) -> Path:
    """``chende`` -> ``workflows/materials/chende.toml``; a path ending in ``.toml`` is taken as is."""
    if name_or_path.endswith(".toml") or "/" in name_or_path:
        path = Path(name_or_path)
    else:
        path = MATERIALS_DIR / f"{name_or_path}.toml"
        if not path.exists():
            known = sorted(p.stem for p in MATERIALS_DIR.glob("*.toml"))
            raise ConfigError(f"{name_or_path}: no such material; known: {', '.join(known)} (or give a .toml path)")
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    return path


def load(name_or_path: str) -> RunConfig:
    """Load and validate a material file given by name or path, and the laboratory CSVs it names.

    The laboratory curves are read here, not when the report needs them, so that a missing or
    malformed CSV stops the run before any stage has started.
    """
    path = resolve_material(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read: {err}") from None
    return load_text(text, str(path))


def load_text(text: str, source: str) -> RunConfig:
    """:func:`loads` of a material file's text, with its laboratory CSVs read relative to the file
    ``source`` it came from (a run directory's copy of its material: the original's folder)."""
    config = loads(text, source=source)
    for i, curve in enumerate(config.lab.cd_curves):
        where = f"{source}: [lab] cd_curves[{i}].file"
        try:
            read_lab_curve(lab_curve_path(config, curve))
        except LabCurveError as err:
            raise ConfigError(f"{where} {err}") from None
    return config


def loads(text: str, *, source: str = "<string>") -> RunConfig:
    """Parse and validate material-file text; ``source`` names it in errors.

    Laboratory CSVs are not opened (the text has no folder to resolve them against): :func:`load` does.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: TOML syntax error: {err}") from None
    if not data:
        raise ConfigError(f"{source}: empty material file; expected the sections "
                          f"{', '.join(f'[{s}]' for s in SECTIONS if s not in OPTIONAL_SECTIONS)}")
    return from_dict(data, source=source)


# --- laboratory curves ---------------------------------------------------------------------------

LAB_COLUMNS = ("eps_a", "q", "eps_v")


class LabCurveError(ValueError):
    """A laboratory CSV that cannot be used; the message names the file, the line and the column."""


def lab_curve_path(config: RunConfig, curve: LabCurve) -> Path:
    """Where ``curve.file`` is: relative to the material file's folder unless absolute."""
    return Path(config.source).parent / curve.file


def read_lab_curve(path) -> dict[str, np.ndarray]:
    """A drained triaxial compression curve from a CSV file, validated.

    Format: a header naming at least the columns ``eps_a,q,eps_v`` (any order; other columns are
    ignored), then one record per row: axial and volumetric strain as fractions (compression
    positive, |ε| < 1) and the deviator stress q in Pa (≥ 0). Lines starting with ``#`` and blank
    lines are skipped.

    Returns
    -------
    dict
        ``eps_a``, ``q``, ``eps_v``: float arrays of shape (n,), n ≥ 2 records; -, Pa, -.

    Raises
    ------
    LabCurveError
        Naming the file, the line and the column: a missing, unreadable or empty file, a missing
        column, a row with the wrong number of values, a value that is not a finite number, a
        strain that is not a fraction (percent given?), a negative q, fewer than two records.
    """
    path = Path(path)
    name = str(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise LabCurveError(f"{name}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise LabCurveError(f"{name}: cannot be read ({err})") from None
    lines = [(i + 1, line) for i, line in enumerate(text.splitlines())
             if line.strip() and not line.lstrip().startswith("#")]
    expected = ",".join(LAB_COLUMNS)
    if not lines:
        raise LabCurveError(f"{name}: empty file (expected a header {expected})")
    rows = list(csv.reader([line for _, line in lines]))
    header = [h.strip() for h in rows[0]]
    missing = [c for c in LAB_COLUMNS if c not in header]
    if missing:
        raise LabCurveError(f"{name}: line {lines[0][0]} (header): columns {','.join(header) or '(none)'}; "
                            f"expected {expected} (missing {', '.join(missing)})")
    if len(set(header)) != len(header):
        raise LabCurveError(f"{name}: line {lines[0][0]} (header): a column is named twice")
    records = list(zip((n for n, _ in lines[1:]), rows[1:]))
    if not records:
        raise LabCurveError(f"{name}: no data rows after the header")
    if len(records) < 2:
        raise LabCurveError(f"{name}: one record; a curve needs at least 2")
    col = {h: j for j, h in enumerate(header)}
    values = {c: np.empty(len(records)) for c in LAB_COLUMNS}
    for k, (line_no, row) in enumerate(records):
        if len(row) != len(header):
            raise LabCurveError(f"{name}: line {line_no}: expected {len(header)} values, got {len(row)}")
        for column in LAB_COLUMNS:
            raw = row[col[column]].strip()
            at = f"{name}: line {line_no}, column {column}"
            try:
                v = float(raw)
            except ValueError:
                raise LabCurveError(f"{at}: {raw!r} is not a number") from None
            if not math.isfinite(v):
                raise LabCurveError(f"{at}: {raw!r} is not a finite number")
            if column != "q" and not abs(v) < 1.0:
                raise LabCurveError(f"{at}: {v:g} is not a strain as a fraction (|strain| < 1; percent given?)")
            if column == "q" and v < 0.0:
                raise LabCurveError(f"{at}: q = {v:g} Pa is negative (compression positive: a drained "
                                    f"compression test has q >= 0)")
            values[column][k] = v
    return values


def from_dict(data: dict, *, source: str = "<dict>") -> RunConfig:
    unknown = [k for k in data if k not in SECTIONS]
    if unknown:
        raise ConfigError(f"{source}: unknown section [{unknown[0]}]; sections are {', '.join(SECTIONS)}")
    sections = {}
    for name, cls in SECTIONS.items():
        if name not in data:
            if name in OPTIONAL_SECTIONS:
                continue
            raise ConfigError(f"{source}: missing section [{name}]")
        sections[name] = _build(cls, data[name], source, name)
    return RunConfig(source=source, **sections)


def dump(config: RunConfig) -> str:
    """The configuration as material-file text; ``loads(dump(c))`` gives ``c`` back."""
    lines: list[str] = []
    for section, table in config.to_dict().items():
        scalars = {k: v for k, v in table.items() if not _is_table_array(v)}
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
        lines.append("")
        for key, value in table.items():
            if _is_table_array(value):
                for item in value:
                    lines.append(f"[[{section}.{key}]]")
                    lines += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
                    lines.append("")
    return "\n".join(lines)


# --- typed construction -------------------------------------------------------------------------

def _build(cls: type, table, source: str, where: str):
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [{where}] must be a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            raise ConfigError(f"{source}: [{where}] unknown key {key!r}; keys are {', '.join(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{source}: [{where}] missing key {name!r}")
            continue
        kwargs[name] = _coerce(table[name], hints[name], source, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except ValueError as err:
        raise ConfigError(f"{source}: [{where}] {err}") from None


def coerce(value, hint, source: str, key: str):
    """``value`` (TOML or JSON data) as the annotation ``hint`` demands, or :class:`ConfigError`."""
    return _coerce(value, hint, source, key)


def _coerce(value, hint, source: str, key: str):
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        errors = []
        for option in options:
            try:
                return _coerce(value, option, source, key)
            except ConfigError as err:
                errors.append(err)
        names = " or ".join(_type_name(o) for o in options)
        raise ConfigError(f"{source}: {key}: expected {names}, got {_describe(value)}")
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{source}: {key}: expected a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], source, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{source}: {key}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, source, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, source, key)
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value)
            if not math.isfinite(value):
                raise ConfigError(f"{source}: {key}: must be a finite number, got {value!r}")
            return value
    elif hint is str:
        if isinstance(value, str):
            return value
    else:  # pragma: no cover - a dataclass annotation this loader does not know
        raise TypeError(f"unsupported annotation {hint!r} for {key}")
    raise ConfigError(f"{source}: {key}: expected {_type_name(hint)}, got {_describe(value)}")


def _type_name(hint) -> str:
    if typing.get_origin(hint) is tuple:
        return "a list"
    if dataclasses.is_dataclass(hint):
        return "a table"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(hint, str(hint))


def _describe(value) -> str:
    kind = {bool: "boolean", int: "integer", float: "number", str: "string", list: "list", dict: "table"}
    return f"{kind.get(type(value), type(value).__name__)} {value!r}"


# --- plain data and TOML text ------------------------------------------------------------------

def _to_plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if getattr(obj, f.name) is not None}
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


def _is_table_array(value) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {value!r} as TOML")
