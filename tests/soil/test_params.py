import math

import pytest

from ac2mpc.errors import ParameterError
from ac2mpc.soil.params import PRESETS, SOIL_KEYS, SoilParams, load_soil_toml, resolve_terrain

GOOD = dict(bekker_kphi=8e5, bekker_kc=2e4, bekker_n=0.9, mohr_cohesion=500.0,
            mohr_friction_deg=25.0, janosi_shear=0.015, elastic_stiffness=1e8, damping=2e4)


def write_toml(tmp_path, values):
    p = tmp_path / "soil.toml"
    p.write_text("".join(f"{k} = {v!r}\n" for k, v in values.items()))
    return p


def test_presets_are_the_papers_soils():
    t1, t2, t3 = (PRESETS[f"terrain-{i}"] for i in (1, 2, 3))
    assert (t1.bekker_kphi, t1.bekker_n, t1.mohr_friction_deg) == (2e6, 1.1, 30.0)
    assert (t2.bekker_kc, t2.janosi_shear, t2.elastic_stiffness) == (1e2, 0.005, 3e8)
    assert (t3.bekker_kc, t3.bekker_n, t3.damping) == (1e5, 0.7, 5e4)
    assert resolve_terrain("rigid").friction == 0.9


def test_toml_round_trip(tmp_path):
    soil = load_soil_toml(write_toml(tmp_path, GOOD))
    assert soil.to_dict() == GOOD
    assert soil.name == "soil"
    assert resolve_terrain(str(tmp_path / "soil.toml")) == soil


def test_elastic_stiffness_is_raised_to_kphi():
    soil = SoilParams(**{**GOOD, "elastic_stiffness": 1e5})
    assert soil.effective_elastic_stiffness == GOOD["bekker_kphi"]


@pytest.mark.parametrize("key", SOIL_KEYS)
def test_missing_key_is_named(tmp_path, key):
    values = {k: v for k, v in GOOD.items() if k != key}
    with pytest.raises(ParameterError, match=f"missing key.*{key}"):
        load_soil_toml(write_toml(tmp_path, values))


def test_unknown_key_is_named(tmp_path):
    with pytest.raises(ParameterError, match="unknown key.*bekker_k1"):
        load_soil_toml(write_toml(tmp_path, {**GOOD, "bekker_k1": 1.0}))


@pytest.mark.parametrize(
    ("key", "value", "shown"),
    [
        ("bekker_kphi", -1.0, r"\[0, 1e\+08\]"),
        ("bekker_kphi", 1e15, r"\[0, 1e\+08\]"),
        ("bekker_kc", 1e7, r"\[0, 1e\+06\]"),
        ("bekker_n", 0.0, r"\(0, 2\]"),
        ("bekker_n", -0.5, r"\(0, 2\]"),
        ("mohr_friction_deg", 0.0, r"\(0, 60\)"),
        ("mohr_friction_deg", 60.0, r"\(0, 60\)"),
        ("mohr_friction_deg", 120.0, r"\(0, 60\)"),
        ("janosi_shear", 0.0, r"\[0.0001, 0.5\]"),
        ("damping", -3.0, r"\[0, 1e\+06\]"),
        ("elastic_stiffness", math.inf, r"\[0, 1e\+10\]"),
        ("elastic_stiffness", 3e10, r"\[0, 1e\+10\]"),
        ("mohr_cohesion", math.nan, r"\[0, 200000\]"),
    ],
)
def test_bad_values_name_field_value_and_range(key, value, shown):
    with pytest.raises(ParameterError, match=f"{key} = .* outside the allowed range {shown}"):
        SoilParams(**{**GOOD, key: value})


def test_a_value_just_outside_its_range_is_shown_with_its_digits():
    """1.0000001e8 was refused as '1e+08 ... outside the allowed range [0, 1e+08]'."""
    with pytest.raises(ParameterError, match=r"bekker_kphi = 100000001\.0 Pa/m\^n is outside "
                                             r"the allowed range \[0, 1e\+08\]"):
        SoilParams(**{**GOOD, "bekker_kphi": 1.00000001e8})
    with pytest.raises(ParameterError, match=r"bekker_kphi = 2e\+08 Pa/m\^n is outside"):
        SoilParams(**{**GOOD, "bekker_kphi": 2e8})  # plainly outside: the short form


def test_a_value_out_of_range_in_a_file_names_the_file(tmp_path):
    f = write_toml(tmp_path, {**GOOD, "elastic_stiffness": -5e7})
    with pytest.raises(ParameterError, match=r"^soil file '.*soil\.toml': elastic_stiffness = "
                                             r"-5e\+07 Pa/m is outside the allowed range"):
        load_soil_toml(f)


def test_non_numeric_and_unreadable_files(tmp_path):
    with pytest.raises(ParameterError, match="bekker_n = 'soft' is not a number"):
        load_soil_toml(write_toml(tmp_path, {**GOOD, "bekker_n": "soft"}))
    bad = tmp_path / "broken.toml"
    bad.write_text("bekker_kphi = = 3")
    with pytest.raises(ParameterError, match="not valid TOML"):
        load_soil_toml(bad)
    with pytest.raises(ParameterError, match="does not exist"):
        load_soil_toml(tmp_path / "absent.toml")
    with pytest.raises(ParameterError, match="neither a preset"):
        resolve_terrain("swamp")


def test_soil_without_strength_is_rejected():
    with pytest.raises(ParameterError, match="carry no load"):
        SoilParams(**{**GOOD, "bekker_kphi": 0.0, "bekker_kc": 0.0})
