"""Settings of the strip-footing analysis (material file section ``[fem]``)."""
from __future__ import annotations

import math
from dataclasses import dataclass


#: Every criterion of ``criteria`` the footing analyses with its own return mapping.
FEM_CRITERIA = ("MC", "DP", "UST", "VE", "LD", "MN")


class SettingsError(ValueError):
    """An invalid setting. ``field`` names the offending field."""

    def __init__(self, field_name: str, message: str):
        super().__init__(f"{field_name}: {message}")
        self.field = field_name
        self.reason = message


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def _check_dilatancy(name: str, value) -> None:
    if isinstance(value, str):
        if value not in ("dem", "associated"):
            raise SettingsError(name, f"must be 'dem', 'associated' or an angle in degrees, got {value!r}")
    elif not (isinstance(value, (int, float)) and math.isfinite(value) and 0 <= value < 90):
        raise SettingsError(name, f"angle must be in [0, 90) degrees, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class FootingSettings:
    """A rigid strip footing on a plane-strain half space (half model)."""

    width: float = 2.0  #: m, footing width B
    gamma: float = 18e3  #: N/m³, soil unit weight (0 = weightless)
    surcharge: float = 0.0  #: Pa, surcharge q0 beside the footing
    rough: bool = True  #: rough (no horizontal slip under the footing) or smooth
    dilatancy: str | float = "dem"  #: "dem" (measured), "associated", or ψ in degrees
    K0: float | None = None  #: -, earth-pressure coefficient at rest; None = Jaky, 1 − sin φ
    young: float | None = None  #: Pa, soil Young's modulus; None = from the DEM fit
    poisson: float | None = None  #: -, soil Poisson's ratio; None = from the DEM fit
    mesh_level: int = 2  #: -, refinement level of the graded mesh (0 = coarsest)
    max_settlement: float = 0.5  #: -, largest settlement as a fraction of B (small strain: a load-path length)
    nonassociated: str = "davis"  #: "davis" (associated with Davis's strength) or "potential" (DP potential)
    compare: tuple[str, ...] = ("MC", "DP")  #: criteria run besides the chosen one
    #: flows at which the chosen criterion's capacity is also computed (each "dem", "associated" or
    #: ψ in degrees, like ``dilatancy``); () = none. Davis's rule makes the capacity depend on ψ.
    dilatancy_sensitivity: tuple[str | float, ...] = (0.0, "dem", 10.0, "associated")
    #: -, mesh level of the ψ-sensitivity runs, every flow run on it (None = ``mesh_level``, where a
    #: flow equal to the main run's shares that run); a coarser level's cost and error are measured
    #: in fem/README.md.
    sensitivity_mesh_level: int | None = None

    def __post_init__(self):
        if not _positive(self.width):
            raise SettingsError("width", f"must be a positive length in m, got {self.width!r}")
        for name in ("gamma", "surcharge"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise SettingsError(name, f"must be >= 0, got {value!r}")
        _check_dilatancy("dilatancy", self.dilatancy)
        for k, value in enumerate(self.dilatancy_sensitivity):
            _check_dilatancy(f"dilatancy_sensitivity[{k}]", value)
        if self.K0 is not None and not _positive(self.K0):
            raise SettingsError("K0", f"must be positive, got {self.K0!r}")
        if self.young is not None and not _positive(self.young):
            raise SettingsError("young", f"must be a positive modulus in Pa, got {self.young!r}")
        if self.poisson is not None and not (math.isfinite(self.poisson) and -1 < self.poisson < 0.5):
            raise SettingsError("poisson", f"must be in (-1, 0.5), got {self.poisson!r}")
        for name in ("mesh_level", "sensitivity_mesh_level"):
            value = getattr(self, name)
            if not (value is None and name == "sensitivity_mesh_level") and not (
                    isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= 8):
                raise SettingsError(name, f"must be an integer in [0, 8], got {value!r}")
        if not (_positive(self.max_settlement) and self.max_settlement < 1):
            raise SettingsError("max_settlement", f"must be in (0, 1), got {self.max_settlement!r}")
        if self.nonassociated not in ("davis", "potential"):
            raise SettingsError("nonassociated", f"must be 'davis' or 'potential', got {self.nonassociated!r}")
        for name in self.compare:
            if name not in FEM_CRITERIA:
                raise SettingsError("compare", f"unknown criterion {name!r}; the FEM supports {', '.join(FEM_CRITERIA)}")
