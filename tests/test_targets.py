"""Calibration targets: the simulate/spectrum JSON layouts, target tables, CSV, and errors."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from gearjax.files.targets import TargetsError, load_targets
from gearjax.signal.spectrum import MeshLines
from gearjax.workflows.reports import lines_report


def report(op, with_floor=True):
    h = jnp.array([[3.2, 1.4, 0.19], [0.37, 1.1, 1.5]])
    s = jnp.stack([h * 1e-3, h * 2e-3], axis=-1)[:, :, None, :]
    ml = MeshLines(h, s, h * 1e-4, s * 0.1, h, s)
    return lines_report(ml, [1435.5, 397.05], [24.75, 30.54, 6.73], op, "m/s^2", with_floor)


def test_a_simulate_report_is_a_target_file(tmp_path):
    p = tmp_path / "sim.json"
    p.write_text(json.dumps(report({"speed_rpm": 1485.0, "load_nm": 316.0, "oil_temp_c": 60.0})))
    t = load_targets(p)
    assert len(t) == 18  # 2 stages x 3 harmonics x (harmonic, lower, upper)
    np.testing.assert_allclose(t.operating_points, [[1485.0, 316.0, 60.0]])
    k = np.nonzero((t.stage == 2) & (t.harmonic == 3) & (t.sideband == 1))[0][0]
    assert t.amplitude[k] == pytest.approx(1.5 * 2e-3)
    assert np.all(t.uncertainty_db == 1.0)


def test_a_spectrum_report_needs_load_and_temperature(tmp_path):
    p = tmp_path / "meas.json"
    p.write_text(json.dumps(report({"shaft_speed_rpm": 2395.2, "channel": "acc", "source": "x.zip"})))
    with pytest.raises(TargetsError, match="has no load_nm; give it as an argument"):
        load_targets(p)
    t = load_targets(p, load_nm=100.0, oil_temp_c=40.0, uncertainty_db=2.0)
    np.testing.assert_allclose(t.operating_points, [[2395.2, 100.0, 40.0]])
    assert np.all(t.uncertainty_db == 2.0)


def test_target_tables_json_and_csv(tmp_path):
    rows = [{"speed_rpm": 1485, "load_nm": 316, "oil_temp_c": 60, "stage": 1, "harmonic": 2, "sideband": 0,
             "amplitude": 1.4, "uncertainty_db": 0.5},
            {"speed_rpm": 1200, "load_nm": 316, "oil_temp_c": 60, "stage": 2, "harmonic": 1, "sideband": -1,
             "amplitude": 0.01}]
    p = tmp_path / "t.json"
    p.write_text(json.dumps({"targets": rows}))
    t = load_targets(p)
    assert t.op_index.tolist() == [0, 1] and t.sideband.tolist() == [0, -1]
    assert t.uncertainty_db.tolist() == [0.5, 1.0]
    c = tmp_path / "t.csv"
    c.write_text("speed_rpm,load_nm,oil_temp_c,stage,harmonic,sideband,amplitude,uncertainty_db\n"
                 "1485,316,60,1,2,0,1.4,0.5\n1200,316,60,2,1,-1,0.01,\n")
    tc = load_targets(c)
    for f in ("operating_points", "op_index", "stage", "harmonic", "sideband", "amplitude", "uncertainty_db"):
        np.testing.assert_allclose(getattr(tc, f), getattr(t, f), err_msg=f)


@pytest.mark.parametrize("change,match", [
    ({"amplitude": 0.0}, "amplitude = 0.0 is not allowed"),
    ({"amplitude": float("nan")}, "amplitude = nan is not allowed"),
    ({"stage": 3}, "stage = 3 is not allowed"),
    ({"harmonic": 0}, "harmonic = 0 must be an integer >= 1"),
    ({"sideband": 0.5}, "sideband = 0.5 must be an integer"),
    ({"speed_rpm": -5}, "operating point outside the model's validity: speed_rpm = -5"),
    ({"oil_temp_c": 400}, "oil_temp_c = 400"),
    ({"colour": "red"}, r"unknown keys \['colour'\]"),
    ({"uncertainty_db": -1}, "uncertainty_db = -1 must be"),
    ({"amplitude": True}, "amplitude = true is not allowed: it must be a number"),
])
def test_bad_targets_raise_named_errors(tmp_path, change, match):
    row = {"speed_rpm": 1485, "load_nm": 316, "oil_temp_c": 60, "stage": 1, "harmonic": 1, "sideband": 0,
           "amplitude": 3.0} | change
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"targets": [row]}))
    with pytest.raises(TargetsError, match=match) as e:
        load_targets(p)
    assert "bad.json: target 1" in str(e.value)


def test_bad_target_files(tmp_path):
    with pytest.raises(TargetsError, match="nope.json: file not found"):
        load_targets(tmp_path / "nope.json")
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(TargetsError, match="not valid JSON"):
        load_targets(p)
    p.write_text(json.dumps({"harmonics": {}}))
    with pytest.raises(TargetsError, match="not a gearjax report: missing 'operating_point'"):
        load_targets(p)
    row = {"speed_rpm": 1485, "load_nm": 316, "oil_temp_c": 60, "stage": 1, "harmonic": 1, "sideband": 0, "amplitude": 3}
    p.write_text(json.dumps({"targets": [row, row | {"harmonic": 2}, row | {"amplitude": 4}]}))
    with pytest.raises(TargetsError, match="x.json: target 3 repeats target 1 .*stage 1, harmonic 1 and sideband 0"):
        load_targets(p)
    # numbers where objects belong: named, not a TypeError from inside the reader
    p.write_text(json.dumps({"targets": [1.0, 2.0]}))
    with pytest.raises(TargetsError, match="x.json: target 1: 1.0 is not a target: a target is an object"):
        load_targets(p)
    p.write_text(json.dumps({"reports": [3]}))
    with pytest.raises(TargetsError, match="x.json: report 1: 3 is not a gearjax report"):
        load_targets(p)
    c = tmp_path / "x.csv"
    c.write_text("speed_rpm,stage,amplitude\n1485,1,3.0\n")
    with pytest.raises(TargetsError, match=r"CSV header lacks \['load_nm'"):
        load_targets(c)
    p.write_text(json.dumps({"targets": []}))
    with pytest.raises(TargetsError, match="no targets"):
        load_targets(p)


def test_lines_below_their_floor_are_null_and_become_upper_bounds(tmp_path):
    """A line at or below its noise floor is not a value in the report: null, with the
    floor in the reason. As targets it is an upper bound at the floor (explicitly marked,
    so it stays one whatever `detect_ratio`), and the fit bounds it at detect_ratio * floor
    as before. A line just above its floor stays a value."""
    from gearjax.workflows.reports import format_lines

    h = jnp.array([[3.2, 1.4, 0.19], [0.37, 1.1, 1.5]])
    s = jnp.stack([h * 1e-3, h * 2e-3], axis=-1)[:, :, None, :]
    hf = h * 1e-4
    hf = hf.at[1, 0].set(0.5)  # stage 2's 1x harmonic (0.37) under a floor of 0.5
    sf = jnp.stack([h * 1.5e-3, h * 1.5e-3], axis=-1)[:, :, None, :]  # lower sidebands below, upper above
    ml = MeshLines(h, s, hf, sf, h, s)
    rep = lines_report(ml, [1435.5, 397.05], [24.75, 30.54, 6.73], {"speed_rpm": 1485.0, "load_nm": 316.0,
                                                                    "oil_temp_c": 60.0}, "m/s^2")
    assert rep["harmonics"]["stage2"]["1"] is None
    assert rep["unresolved_harmonics"] == {"stage2": {"1": rep["unresolved_harmonics"]["stage2"]["1"]}}
    assert rep["unresolved_harmonics"]["stage2"]["1"].startswith("below the noise floor (0.5 m/s^2)")
    assert rep["harmonics"]["stage2"]["2"] == pytest.approx(1.1)
    for st in ("stage1", "stage2"):
        for i in ("1", "2", "3"):
            sb = rep["sidebands"][st][i]
            assert sb["lower"] is None and sb["upper"] == pytest.approx(float(h[int(st[-1]) - 1, int(i) - 1]) * 2e-3)
            assert sb["unresolved"].startswith("lower: below the noise floor")
    text = format_lines(rep, "x")
    assert "1x f_m: <      0.5 [      0.5]" in text and "lower sideband <   0.0048 [   0.0048]" in text
    p = tmp_path / "rep.json"
    p.write_text(json.dumps(rep))
    t = load_targets(p)
    assert len(t) == 18
    k = np.nonzero((t.stage == 2) & (t.harmonic == 1) & (t.sideband == 0))[0][0]
    assert t.upper_bound[k] and t.amplitude[k] == 0.5 and t.floor[k] == 0.5
    assert t.upper_bound.sum() == 1 + 6  # the harmonic and every lower sideband
    assert not t.upper_bound[(t.sideband == 1)].any()


def test_upper_bound_key_in_tables(tmp_path):
    c = tmp_path / "t.csv"
    c.write_text("speed_rpm,load_nm,oil_temp_c,stage,harmonic,sideband,amplitude,upper_bound\n"
                 "1485,316,60,1,1,0,1.4,false\n1485,316,60,1,1,-1,0.01,true\n")
    assert load_targets(c).upper_bound.tolist() == [False, True]
    c.write_text("speed_rpm,load_nm,oil_temp_c,stage,harmonic,sideband,amplitude,upper_bound\n1485,316,60,1,1,0,1.4,maybe\n")
    with pytest.raises(TargetsError, match=r"t.csv: target 1: upper_bound = 'maybe' must be true or false"):
        load_targets(c)
