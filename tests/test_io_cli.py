import json
from pathlib import Path

import numpy as np
import pytest

import gearjax as gj
from gearjax.cli import main
from gearjax.files.gearbox_file import default_gearbox_path

ROOT = Path(__file__).resolve().parent.parent


def test_example_file_is_the_embedded_default():
    assert (ROOT / "calibration" / "configs" / "thesis_gearbox.toml").read_text() == default_gearbox_path().read_text()


def test_thesis_defaults(thesis):
    gb, op = thesis
    assert float(op.speed) * 60 / (2 * np.pi) == pytest.approx(1485.0)
    assert float(op.load_torque) == 316.0
    assert float(op.oil_temperature) == pytest.approx(333.15)
    assert float(gb.motor.inertia) == 0.129
    assert isinstance(gb.friction, gj.XuKahramanEHL)
    # ISO-derived stiffness density ~1.1e10 N/m^2 (docs/model/stiffness.md)
    for s in gb.stages:
        assert float(s.stiffness_density) == pytest.approx(1.1e10, rel=0.05)


def edited(tmp_path, old, new):
    text = default_gearbox_path().read_text()
    assert old in text
    p = tmp_path / "gb.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old,new,match", [
    ("face_width_mm = 25.0", "face_width_m = 0.025", r"unknown key 'face_width_m' in \[stage 1\]"),
    ("face_width_mm = 25.0", "", r"missing key 'face_width_mm' in \[stage 1\]"),
    ("face_width_mm = 25.0", 'face_width_mm = "25 mm"', r"face_width_mm = '25 mm' is invalid: expected a finite number"),
    ("face_width_mm = 25.0", "face_width_mm = -25.0", r"face_width_mm = -25.0 is invalid: expected a number > 0"),
    ("poisson_ratio = 0.3", "poisson_ratio = 0.7", r"\[stage 1\] poisson_ratio = 0.7 is not allowed: it must lie in \[0, 0.5\)"),
    ('pinion_hand = "LH"', 'pinion_hand = "left"', r"pinion_hand = 'left' is invalid: expected 'LH' or 'RH'"),
    ("profile_shift_pinion = 0.154", "profile_shift_pinion = 0.0", r"stage 2: interference"),
    ("[load]\n", "[lod]\n", r"unknown top-level key 'lod'"),
    ("inertia_kgm2 = 0.129", "inertia_kgm2 = 0.0", r"\[motor\] inertia_kgm2 = 0.0 is invalid"),
    ('model = "ehl"', 'model = "magic"', r"\[friction\] friction model = 'magic' is not known"),
    ("weights = { y_p1 = 1.0 }", "weights = { q_p1 = 1.0 }", r"\[sensor\] weights"),
    ("speed_rpm = 1485.0", "speed_rpm = 0.0", r"\[operating_point\] speed_rpm = 0.0 is invalid"),
])
def test_gearbox_file_errors(tmp_path, old, new, match):
    p = edited(tmp_path, old, new)
    with pytest.raises(gj.GearboxFileError, match=match) as e:
        gj.load_gearbox(p)
    assert str(p) in str(e.value)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(gj.GearboxFileError, match="not found"):
        gj.load_gearbox(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[stage]\nteeth = ")
    with pytest.raises(gj.GearboxFileError, match="not valid TOML"):
        gj.load_gearbox(bad)


def test_explicit_values_override_iso(tmp_path):
    p = edited(tmp_path, 'stiffness_density_n_per_mm_um = "iso"', "stiffness_density_n_per_mm_um = 12.5")
    gb, _ = gj.load_gearbox(p)
    assert float(gb.stages[0].stiffness_density) == pytest.approx(12.5e9)


def test_cli_geometry_json(capsys):
    main(["geometry", "--json"])
    rep = json.loads(capsys.readouterr().out)
    s1, s2 = rep["stages"]
    for key in ("alpha_t_deg", "beta_b_deg", "base_radius_mm", "L_CD_mm", "eps_alpha", "eps_beta", "pairs"):
        assert key in s1 and key in s2
    assert s1["eps_alpha"] == pytest.approx(1.669, abs=1e-3) and s2["L_CD_mm"] == pytest.approx(9.188, abs=1e-3)
    assert s1["base_radius_mm"] == pytest.approx([37.663, 30.520], abs=1e-3)
    assert (s1["pairs"], s2["pairs"]) == (5, 3)


def test_cli_bad_config_message(tmp_path, capsys):
    with pytest.raises(SystemExit, match="gearbox file not found"):
        main(["geometry", "--config", str(tmp_path / "missing.toml")])


@pytest.mark.slow
def test_cli_simulate_json(capsys):
    main(["simulate", "--json", "--duration", "0.05", "--settle", "0.02", "--no-progress", "--set", "wear_ratio_1=0.02"])
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert rep["operating_point"] == {"speed_rpm": pytest.approx(1485.0), "load_nm": 316.0, "oil_temp_c": pytest.approx(60.0)}
    assert rep["mesh_frequency_hz"][0] == pytest.approx(1435.5)
    assert rep["shaft_frequency_hz"][0] == pytest.approx(24.75)
    assert rep["units"] == "m/s^2" and rep["sensor_filter"] == "sinc2"  # the default, "auto", resolved
    for st in ("stage1", "stage2"):
        assert set(rep["harmonics"][st]) == {"1", "2", "3"}
        assert all(np.isfinite(v) and v > 0 for v in rep["harmonics"][st].values())
        # 0.05 s gives 20 Hz bins: the sidebands 24.75 and 30.5 Hz from their harmonics are 1.24
        # and 1.53 bins away, inside the Hann main lobe (2 bins), so they are not values
        sb = rep["sidebands"][st]["1"]
        assert sb["lower"] is None and sb["upper"] is None
        assert sb["unresolved"].startswith("unresolved: the sidebands lie 1.")
    assert "a window at least 1.62 times longer" in rep["sidebands"]["stage1"]["1"]["unresolved"]
    # too coarse as well for a floor within f_r/2 of a line, so it is null, and says so
    assert rep["noise_floor"] == {"harmonics": None, "sidebands": None}
    assert "no noise floor" in cap.err


def test_cli_simulate_bad_input():
    # a value from the command line is named as set there, not as one the file holds
    with pytest.raises(SystemExit, match=r"thesis_gearbox.toml \(with speed_rpm = -3.0 set\): \[operating_point\] "
                       r"speed_rpm = -3.0 is invalid: expected a number > 0"):
        main(["simulate", "--speed-rpm", "-3"])
    with pytest.raises(SystemExit, match=r"\(with wear_ratio_1 = 0.01, load_nm = -5.0 set\): \[operating_point\] "
                       r"load_nm = -5 N m is not allowed"):
        main(["simulate", "--set", "wear_ratio_1=0.01", "--load-nm", "-5"])
    with pytest.raises(SystemExit, match=r"wear_ratio = 1.5 is not allowed: it must lie in \[0, 1\)"):
        main(["simulate", "--set", "wear_ratio_1=1.5"])
    with pytest.raises(SystemExit, match="unknown parameter 'wear'"):
        main(["simulate", "--set", "wear=0.1"])
    with pytest.raises(SystemExit, match=r"settle = 5e-05 s is too short for sensor_filter = 'sinc2'"):
        main(["simulate", "--sensor-filter", "sinc2", "--settle", "5e-5", "--duration", "0.01", "--no-progress"])
    with pytest.raises(SystemExit, match=r"Settings.settle = 0.0 s is too short for Settings.sensor_filter = 'sinc2'"):
        main(["sweep", "--grid", "wear_ratio_1=0,0.01", "--out", "s.nc", "--settle", "0", "--sensor-filter", "sinc2"])
    with pytest.raises(SystemExit, match="--sensor-filter sinc2: a --manifest calibration reads the bearing forces"):
        main(["calibrate", "--manifest", "runs.toml", "--fit", "mesh_damping_ratio", "--sensor-filter", "sinc2"])


@pytest.mark.parametrize("argv, message", [
    (["simulate", "--dt", "0"], "argument --dt: 0 is not allowed: it must be a finite number > 0 s"),
    (["simulate", "--duration", "-1"], "argument --duration: -1 is not allowed: it must be a finite number > 0 s"),
    (["simulate", "--settle", "nan"], "argument --settle: nan is not allowed: it must be a finite number >= 0 s"),
    (["sweep", "--grid", "wear_ratio_1=0,0.01", "--out", "{tmp}/s.nc", "--dt", "0"], "argument --dt: 0 is not allowed"),
    (["sweep", "--grid", "wear_ratio_1=0,0.01", "--out", "{tmp}/missing/s.nc"], "argument --out: .* does not exist"),
    (["sweep", "--grid", "wear_ratio_1=0,0.01", "--out", "{tmp}/s.nc", "--chunk", "0"], "it must be an integer >= 1"),
    (["calibrate", "--targets", "t.json", "--fit", "mesh_damping_ratio", "--starts", "0"],
     "argument --starts: 0 is not allowed: it must be an integer >= 1"),
    (["calibrate", "--targets", "t.json", "--fit", "mesh_damping_ratio", "--max-iter", "0"], "argument --max-iter: 0"),
    (["calibrate", "--targets", "t.json", "--fit", "mesh_damping_ratio", "--duration", "-0.1"], "argument --duration"),
    (["calibrate", "--targets", "t.json", "--fit", "mesh_damping_ratio", "--json", "{tmp}/no/r.json"],
     "argument --json: .* does not exist"),
    (["calibrate", "--targets", "t.json", "--fit", "mesh_damping_ratio", "--plot", "{tmp}/no/r.png"], "argument --plot"),
    (["spectrum", "r.csv", "--shaft-hz", "0", "--teeth", "20"], "argument --shaft-hz: 0 is not allowed: it must be a "
     "finite number > 0 Hz"),
    (["spectrum", "r.csv", "--shaft-hz", "24", "--teeth", "0"], "argument --teeth: 0 is not allowed"),
    (["spectrum", "r.csv", "--shaft-hz", "24", "--teeth", "2.5"], "argument --teeth: '2.5' is not an integer"),
    (["spectrum", "r.csv", "--channel", "-1", "--teeth", "20"], "argument --channel: -1 is not allowed: a column index "
     "counts from 0"),
    (["spectrum", "r.csv", "--teeth", "20", "--plot", "{tmp}/no/p.png"], "argument --plot: .* does not exist"),
])
def test_cli_numeric_flags_and_output_folders_are_checked_before_any_work(tmp_path, capsys, argv, message):
    """A bad number or an output into a missing folder stops the command at parsing, with
    the flag, the value and what is allowed: no traceback, no file, no work lost at the end."""
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    import re

    assert re.search(message, capsys.readouterr().err), argv
    assert list(tmp_path.iterdir()) == []  # nothing created (no OUT.parts of a sweep)


def test_settings_and_simulate_check_the_step_first(thesis):
    gb, op = thesis
    with pytest.raises(ValueError, match=r"dt = 0 s is not allowed: it must be a finite number > 0"):
        gj.simulate(gb, op, dt=0, duration=0.01)
    for kw, msg in [(dict(dt=0.0), "Settings.dt = 0.0 s is not allowed"), (dict(duration=-1.0), "Settings.duration"),
                    (dict(settle=float("nan")), "Settings.settle"), (dict(harmonics=0), "Settings.harmonics = 0"),
                    (dict(sidebands=1.5), "Settings.sidebands = 1.5")]:
        with pytest.raises(ValueError, match=msg):
            gj.Settings(**kw)


def test_json_reports_have_no_nan_or_infinity():
    from gearjax.cli import _dumps

    text = _dumps({"a": float("nan"), "b": [1.0, float("inf"), -float("inf")], "c": {"d": np.float64("nan")}, "e": 2})
    assert json.loads(text) == {"a": None, "b": [1.0, None, None], "c": {"d": None}, "e": 2}
    assert "NaN" not in text and "Infinity" not in text


def test_implausible_values_need_a_flag(capsys):
    """A gear mass in grams (0.9 kg written 900) is possible for some gear but implies
    6.5e6 kg/m^3 for this one (0.9 kg in a 42.1 mm tip radius and 25 mm face: 6464 kg/m^3
    as given): an error naming the mass, the density and the flag; with the flag it loads."""
    from gearjax.files.gearbox_file import plausibility

    with pytest.raises(SystemExit, match=r"stage 1: the pinion mass 900 kg .* implies a density of 6.46e\+06 kg/m\^3 "
                       r".*pass --allow-implausible"):
        main(["geometry", "--set", "mass_pinion_kg_1=900"])
    main(["geometry", "--json", "--set", "mass_pinion_kg_1=900", "--allow-implausible"])
    assert json.loads(capsys.readouterr().out)
    gb, _ = gj.load_gearbox(values={"mass_gear_kg_2": 0.00362}, allow_implausible=True)
    assert len(plausibility(gb)) == 1 and "stage 2: the gear mass" in plausibility(gb)[0]
    assert plausibility(gj.load_gearbox()[0]) == []
    # single values out of their registry entry's plausible range
    for name, value, msg in [("young_modulus_gpa_2", 3.0, r"\[stage 2\] young_modulus_gpa = 3 GPa is possible but "
                              r"implausible: expected 40 to 700 GPa"),
                             ("stiffness_density_n_per_mm_um_1", 0.011, "stiffness_density_n_per_mm_um = 0.011"),
                             ("roughness_um_1", 7.0, r"roughness_um = 7 um .* expected 0.005 to 5 um"),
                             ("oil_density_15c_kg_per_l", 2.5, r"\[oil\] density_15c_kg_per_l = 2.5")]:
        with pytest.raises(gj.files.gearbox_file.GearboxFileError, match=rf"\(with {name} = {value!r} set\): .*{msg}"):
            gj.load_gearbox(values={name: value})
        assert gj.load_gearbox(values={name: value}, allow_implausible=True)
        # the gearbox file may say so itself, for that file only
        assert gj.load_gearbox(values={name: value, "allow_implausible": True})


def test_the_gearbox_file_can_allow_implausible_values(tmp_path):
    """`allow_implausible = true` at the top of a file accepts its implausible values, as the
    flag does; anything but a TOML boolean is refused by name; false changes nothing."""
    text = (gj.files.gearbox_file.default_gearbox_path().read_text()
            .replace("mass_pinion_kg = 0.90", "mass_pinion_kg = 900", 1))
    assert "mass_pinion_kg = 900" in text
    bad = tmp_path / "grams.toml"
    bad.write_text(text)
    with pytest.raises(gj.files.gearbox_file.GearboxFileError, match=r"grams.toml: implausible values: stage 1: the "
                       r"pinion mass 900 kg.*write allow_implausible = true at the top of the gearbox file"):
        gj.load_gearbox(bad)
    bad.write_text("allow_implausible = false\n" + text)
    with pytest.raises(gj.files.gearbox_file.GearboxFileError, match="implausible values"):
        gj.load_gearbox(bad)
    ok = tmp_path / "allowed.toml"
    ok.write_text("allow_implausible = true\n" + text)
    gb, _ = gj.load_gearbox(ok)
    assert float(gb.stages[0].mass_p) == 900.0
    for v in ('"yes"', "1"):
        ok.write_text(f"allow_implausible = {v}\n" + text)
        with pytest.raises(gj.files.gearbox_file.GearboxFileError,
                           match=r"\[top level\] allow_implausible = .* is invalid: expected true or false"):
            gj.load_gearbox(ok)


def test_oil_grades_are_data(tmp_path):
    """The four grades of thesis Table 4-5 by name: their Walther lines pass through the
    table's viscosities at 40 and 100 degC (to 0.5 %, the acceptance; they agree to 1e-12)
    and their densities are its specific gravities. In a gearbox file `grade` gives the
    values, keys beside it override them, and a file needs a grade or all three values."""
    table = {"VG100EP": (100, 10.95, 0.885), "VG320EP": (320, 23.5, 0.901), "VG650EP": (650, 49.5, 0.918),
             "VG1000EP": (1000, 71.0, 0.927)}
    for name, (n40, n100, sg) in table.items():
        oil = gj.oil_grade(name)
        assert float(oil.kinematic_viscosity(313.15)) * 1e6 == pytest.approx(n40, rel=1e-12)
        assert float(oil.kinematic_viscosity(373.15)) * 1e6 == pytest.approx(n100, rel=1e-12)
        assert float(oil.density15) == pytest.approx(sg * 1e3, rel=1e-12)
        gb, _ = gj.load_gearbox(values={"oil_grade": name})
        assert float(gb.oil.nu40) == float(oil.nu40) and float(gb.oil.nu100) == float(oil.nu100)
    assert gj.oil_grade("vg 320 ep") == gj.load_gearbox()[0].oil  # the thesis oil, by its grade
    # docs/model/friction.md's table of dynamic viscosities (60 degC)
    for name, eta in (("VG100EP", 33.9), ("VG320EP", 93.5), ("VG650EP", 201.3), ("VG1000EP", 305.7)):
        assert round(float(gj.oil_grade(name).dynamic_viscosity(333.15)) * 1e3, 1) == eta
    gb, _ = gj.load_gearbox(values={"oil_grade": "VG1000EP", "oil_density_15c_kg_per_l": 0.95})
    assert float(gb.oil.nu40) == pytest.approx(1000e-6) and float(gb.oil.density15) == pytest.approx(950.0)
    with pytest.raises(gj.files.gearbox_file.GearboxFileError, match=r"\[oil\] oil grade 'VG68' is not known; known "
                       r"grades: VG100EP, VG320EP, VG650EP, VG1000EP"):
        gj.load_gearbox(values={"oil_grade": "VG68"})
    text = gj.files.gearbox_file.default_gearbox_path().read_text().replace('grade = "VG320EP"', "viscosity_40c_cst = 320.0")
    f = tmp_path / "oil.toml"
    f.write_text(text)
    with pytest.raises(gj.files.gearbox_file.GearboxFileError, match=r"oil.toml: \[oil\] needs a grade .* or all of "
                       r"viscosity_40c_cst, viscosity_100c_cst, density_15c_kg_per_l; missing viscosity_100c_cst, "
                       r"density_15c_kg_per_l"):
        gj.load_gearbox(f)
