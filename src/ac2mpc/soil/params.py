"""Soil parameters (SCM, Chrono's order and units), presets and user soil files."""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from ac2mpc.errors import ParameterError, check_range
from ac2mpc.files import content_key

SOIL_RANGES: dict[str, tuple[float, float, str]] = {
    "bekker_kphi": (0.0, 1e8, "Pa/m^n"),
    "bekker_kc": (0.0, 1e6, "Pa/m^(n-1)"),
    "bekker_n": (0.0, 2.0, ""),
    "mohr_cohesion": (0.0, 2e5, "Pa"),
    "mohr_friction_deg": (0.0, 60.0, "deg"),
    "janosi_shear": (1e-4, 0.5, "m"),
    "elastic_stiffness": (0.0, 1e10, "Pa/m"),
    "damping": (0.0, 1e6, "Pa s/m"),
}
"""The physical range of each soil parameter, checked on load. Measured soils (Wong, *Theory
of Ground Vehicles*, tables of Bekker and Mohr-Coulomb parameters; Chrono's SCM demos and
the terrains of docs/plant.md) lie well inside, with margin: K_phi 0.2-5.3 MN/m^(n+2) (snow to
LETE sand; here up to 1e8, 20 times the stiffest), K_c up to about 0.1 MN (1e6), n 0.5-1.6
(up to 2), cohesion up to 69 kPa (heavy clay; 2e5), friction angles 6-38 deg (up to 60),
Janosi K 1 mm - 6 cm (0.1 mm - 0.5 m), K_e 2e7-4e8 in Chrono's demos (up to 1e10), damping
3e4-5e4 (1e6). A soil at every upper bound at once still runs (``tests/vehicle/
test_plant.py``: wheel loads at most 27 kN, 4 times the static load). The limits that the
integration sets: K_e above about 1e10 rings at the 3 ms step (a vehicle at rest on K_e =
3e10 saw 56 kN on a wheel, on 1e11 158 kN), and K_phi of 1e10-1e15 gave forces many times
the vehicle's weight and speeds of hundreds of m/s. A soil too soft to carry the vehicle
lets a wheel sink below its hub; the plant refuses that state (``PLAUSIBLE`` in
:mod:`ac2mpc.vehicle.plant`)."""
_OPEN_LOW = {"bekker_n", "mohr_friction_deg"}
_OPEN_HIGH = {"mohr_friction_deg"}


@dataclass(frozen=True)
class SoilParams:
    """Parameters of the Soil Contact Model (SCM); SI units throughout.

    Validated at construction against :data:`SOIL_RANGES`: a value outside raises
    :class:`ParameterError` naming the field, the value and the allowed range.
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
    """Mohr-Coulomb internal friction angle phi [deg]."""
    janosi_shear: float
    """Janosi-Hanamoto shear deformation modulus K [m]."""
    elastic_stiffness: float
    """Elastic unload/reload stiffness K_e [Pa/m]; raised to K_phi if lower, as Chrono does."""
    damping: float
    """Damping R [Pa s/m]: pressure added per unit of the surface's downward speed."""
    name: str = "custom"
    """Label only; not a physical parameter."""

    def __post_init__(self) -> None:
        for key, (low, high, unit) in SOIL_RANGES.items():
            check_range(key, getattr(self, key), low, high, unit=unit,
                        low_open=key in _OPEN_LOW, high_open=key in _OPEN_HIGH)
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


def read_toml(path: str | Path, what: str = "terrain file") -> dict:
    """A TOML file's contents; an unreadable or invalid file is a clear error naming it."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"{what} {str(p)!r} does not exist") from None
    except IsADirectoryError:
        raise ParameterError(f"{what} {str(p)!r} is a folder, not a TOML file") from None
    except UnicodeDecodeError:
        raise ParameterError(f"{what} {str(p)!r} is not a text (UTF-8) TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{what} {str(p)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ParameterError(f"{what} {str(p)!r} cannot be read: {exc.strerror}") from None


def load_soil_toml(path: str | Path) -> SoilParams:
    """Read a soil from a TOML file holding exactly the keys of :data:`SOIL_KEYS`."""
    return soil_from_table(read_toml(path, "soil file"), Path(path))


def soil_from_table(data: dict, p: Path) -> SoilParams:
    """A soil from a soil file's contents (exactly the keys of :data:`SOIL_KEYS`)."""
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
    try:
        return SoilParams(**{k: float(data[k]) for k in SOIL_KEYS}, name=p.stem)
    except ParameterError as exc:  # a value out of its range: which file
        raise ParameterError(f"soil file {str(p)!r}: {exc}") from None


def terrain_key(spec: str) -> str:
    """What a run on terrain ``spec`` depends on, in :func:`resolve_terrain`'s order: a
    preset's or a course's name, else the file's contents
    (:func:`ac2mpc.files.content_key`: a copy or another spelling of its path is the same
    terrain, an edited file is not)."""
    from ac2mpc.soil.course import COURSES

    if spec in PRESETS or spec == "rigid" or spec in COURSES:
        return spec
    return content_key(spec)


def resolve_terrain(spec: str):
    """A terrain from a preset name (``terrain-1/2/3``, ``rigid``) or a TOML file path: a
    soil file (the eight soil keys) or a course file (``[[segment]]`` tables,
    :mod:`ac2mpc.soil.course`)."""
    if spec in PRESETS:
        return PRESETS[spec]
    if spec == "rigid":
        return RigidGround()
    from ac2mpc.soil.course import COURSES, parse_course

    if spec in COURSES:
        return COURSES[spec]
    if spec.lower().endswith(".toml") or Path(spec).is_file():
        data = read_toml(spec)  # read once: a course or a soil
        if "segment" in data:
            return parse_course(data, Path(spec))
        return soil_from_table(data, Path(spec))
    raise ParameterError(
        f"terrain = {spec!r} is neither a preset ({', '.join(TERRAIN_NAMES)}, "
        f"{', '.join(COURSES)}) nor a .toml file"
    )
