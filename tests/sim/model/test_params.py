"""Parameter sets: every value sourced, TOML round trip, errors that name key and file."""

import pytest

from sim.core.errors import InputError
from sim.model.params import SPECS, dumps_toml, load_params, load_preset


def test_model4_preset_values_and_sources():
    p = load_preset("model4")
    assert p.mass_kg == 62.8 and p.coefficient("mass_kg").source.startswith("Table 2.1")
    assert p.drag_x_kg_m == 47.70
    assert p.added_mass_z_kg == 397.6
    assert p.roll_damping_kg_m2 == pytest.approx(14 * 2.11 * 0.714**2)
    assert p.fin_lever_arm_m == pytest.approx(0.714 / 2 + 0.12)  # bB/2 + fB (Eq. 4.18)
    for c in p.coefficients():
        assert c.unit and c.source, c.name


def test_export_load_round_trip(tmp_path):
    p = load_preset().replace(source="calibrated: test", drag_y_kg_m=40.0)
    path = tmp_path / "p.toml"
    path.write_text(dumps_toml(p))
    q = load_params(path)
    assert q == p
    assert q.coefficient("drag_y_kg_m").source == "calibrated: test"
    assert len(q.coefficients()) == len(SPECS)


def test_partial_file_overrides_and_says_so(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[hydro]\ndrag_x_kg_m = 50\n[fin]\nrays_per_fin = 17\n')
    p = load_params(path)
    assert p.drag_x_kg_m == 50.0 and isinstance(p.drag_x_kg_m, float)
    assert p.coefficient("drag_x_kg_m").source == f"file: {path}"
    assert p.coefficient("rays_per_fin").source == load_preset().coefficient("rays_per_fin").source
    assert p.mass_kg == 62.8


@pytest.mark.parametrize(
    "text,match",
    [
        ("[hydro]\ndrag_q = 1.0\n", "hydro.drag_q"),
        ("[nonsense]\nx = 1\n", "'nonsense'"),
        ('[hydro]\ndrag_x_kg_m = "fast"\n', "hydro.drag_x_kg_m must be a number"),
        ("[hydro]\ndrag_x_kg_m = true\n", "drag_x_kg_m must be a number"),
        ("[fin]\nrays_per_fin = 16.5\n", "rays_per_fin must be an integer"),
        ("[body]\nmass_kg = -3.0\n", "mass_kg must be > 0"),
        ("[body]\nmass_kg = nan\n", "must be finite"),
        ('[body]\nmass_kg = { value = 60.0, unit = "lb" }\n', "in kg"),
        ("[body\nmass_kg = 1\n", "malformed TOML"),
        ('preset = "model9"\n', "unknown parameter preset"),
    ],
)
def test_bad_files_name_the_key_and_the_file(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as info:
        load_params(path)
    assert str(path) in str(info.value) or "preset" in match


def test_missing_file_and_unknown_preset():
    with pytest.raises(InputError, match="no such parameter file"):
        load_params("/nonexistent/p.toml")
    with pytest.raises(InputError, match="unknown parameter preset 'nope'"):
        load_preset("nope")
