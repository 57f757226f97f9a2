"""Soil parameters (SCM, Chrono's order and units), presets and user soil files."""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from ac2mpc.errors import ParameterError, check_range


@dataclass(frozen=True)
class SoilParams:
    """Parameters of the Soil Contact Model (SCM); SI units throughout.

    Validated at construction: a bad value raises :class:`ParameterError` naming the field,
    the value and the allowed range.
    """

    bekker_kphi: float
    """Frictional modulus K_phi [Pa/m^n]."""
    bekker_kc: float
    """Cohesive modulus K_c [Pa/m^(n-1)]; divided by the patch size b."""
    bekker_n: float
    """Sinkage exponent n [-]."""
    mohr_cohesion: float
    """Mohr-Coulomb cohesion c [Pa]."""
    mohr_friction_deg: float
    """Mohr-Coulomb internal friction angle phi [deg], in (0, 90)."""
    janosi_shear: float
    """Janosi-Hanamoto shear deformation modulus K [m]."""
    elastic_stiffness: float
    """Elastic unload/reload stiffness K_e [Pa/m]; raised to K_phi if lower, as Chrono does."""
    damping: float
    """Damping R [Pa s/m]: pressure added per unit of the surface's downward speed."""
    name: str = "custom"
    """Label only; not a physical parameter."""

    def __post_init__(self) -> None:
        check_range("bekker_kphi", self.bekker_kphi, 0.0, None, unit="Pa/m^n")
        check_range("bekker_kc", self.bekker_kc, 0.0, None, unit="Pa/m^(n-1)")
        check_range("bekker_n", self.bekker_n, 0.0, 3.0, low_open=True)
        check_range("mohr_cohesion", self.mohr_cohesion, 0.0, None, unit="Pa")
        check_range("mohr_friction_deg", self.mohr_friction_deg, 0.0, 90.0, low_open=True,
                    high_open=True, unit="deg")
        check_range("janosi_shear", self.janosi_shear, 0.0, None, low_open=True, unit="m")
        check_range("elastic_stiffness", self.elastic_stiffness, 0.0, None, unit="Pa/m")
        check_range("damping", self.damping, 0.0, None, unit="Pa s/m")
        if self.bekker_kphi == 0.0 and self.bekker_kc == 0.0:
            raise ParameterError(
                "bekker_kphi = 0 and bekker_kc = 0: the soil would carry no load; "
                "at least one must be > 0"
            )

    @property
    def effective_elastic_stiffness(self) -> float:
        """K_e as used by the model: max(K_e, K_phi) (Chrono's rule)."""
        return max(self.elastic_stiffness, self.bekker_kphi)

    @property
    def tan_friction(self) -> float:
        return math.tan(math.radians(self.mohr_friction_deg))

    def to_dict(self) -> dict[str, float]:
        d = asdict(self)
        d.pop("name")
        return d


SOIL_KEYS: tuple[str, ...] = tuple(f.name for f in fields(SoilParams) if f.name != "name")

#: The paper's soils (docs/plant.md, Terrains); cohesion 0 as in Chrono's HMMWV demos.
PRESETS: dict[str, SoilParams] = {
    "terrain-1": SoilParams(2e6, 0.0, 1.1, 0.0, 30.0, 0.01, 2e8, 3e4, name="terrain-1"),
    "terrain-2": SoilParams(1e6, 1e2, 1.0, 0.0, 20.0, 0.005, 3e8, 3e4, name="terrain-2"),
    "terrain-3": SoilParams(5e5, 1e5, 0.7, 0.0, 14.0, 0.02, 2e7, 5e4, name="terrain-3"),
}


@dataclass(frozen=True)
class RigidGround:
    """Non-deforming flat ground; the vehicle rolls on slip-based tyres."""

    friction: float = 0.9
    """Peak tyre-road friction coefficient [-]."""
    name: str = "rigid"

    def __post_init__(self) -> None:
        check_range("friction", self.friction, 0.0, 2.0, low_open=True)


Terrain = SoilParams | RigidGround

TERRAIN_NAMES: tuple[str, ...] = (*PRESETS, "rigid")


def load_soil_toml(path: str | Path) -> SoilParams:
    """Read a soil from a TOML file holding exactly the keys of :data:`SOIL_KEYS`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"soil file {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise ParameterError(f"soil file {str(p)!r} is a folder, not a TOML file") from None
    except UnicodeDecodeError:
        raise ParameterError(f"soil file {str(p)!r} is not a text (UTF-8) TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"soil file {str(p)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ParameterError(f"soil file {str(p)!r} cannot be read: {exc.strerror}") from None
    missing = [k for k in SOIL_KEYS if k not in data]
    unknown = sorted(k for k in data if k not in SOIL_KEYS)
    if unknown:
        raise ParameterError(
            f"soil file {str(p)!r}: unknown key(s) {', '.join(unknown)}; "
            f"allowed keys are {', '.join(SOIL_KEYS)}"
        )
    if missing:
        raise ParameterError(
            f"soil file {str(p)!r}: missing key(s) {', '.join(missing)}; "
            f"required keys are {', '.join(SOIL_KEYS)}"
        )
    for k in SOIL_KEYS:
        v = data[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"soil file {str(p)!r}: {k} = {v!r} is not a number")
    return SoilParams(**{k: float(data[k]) for k in SOIL_KEYS}, name=p.stem)


def resolve_terrain(spec: str) -> Terrain:
    """A terrain from a preset name (``terrain-1/2/3``, ``rigid``) or a TOML file path."""
    if spec in PRESETS:
        return PRESETS[spec]
    if spec == "rigid":
        return RigidGround()
    if spec.endswith(".toml") or Path(spec).is_file():
        return load_soil_toml(spec)
    raise ParameterError(
        f"terrain = {spec!r} is neither a preset ({', '.join(TERRAIN_NAMES)}) nor a .toml file"
    )
