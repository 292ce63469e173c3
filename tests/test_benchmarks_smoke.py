"""Benchmarks run in CI only in their quick smoke mode, with no timing assertions."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_forward_step_quick(tmp_path):
    spec = importlib.util.spec_from_file_location("forward_step", ROOT / "benchmarks" / "forward_step.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "fw.json"
    mod.main(["--quick", "--json", str(out)])
    rows = json.loads(out.read_text())["rows"]
    assert [r["friction"] for r in rows] == ["ehl", "constant", "none"]
    assert all(r["us_per_rk4_step"] > 0 for r in rows)
    sim = json.loads(out.read_text())["simulate_rows"]
    assert [r["path"] for r in sim] == ["diffrax, RK4Unrolled", "diffrax, tableau RK4", "gj.simulate",
                                      "gj.simulate, sinc2 sensor"]
    err = json.loads(out.read_text())["error_rows"]
    assert [r["gears"] for r in err] == ["exact gears", "grade-6 errors", "grade-6 + wear variation"]
    assert err[0]["x_exact_median"] == 1.0 and all(r["us_per_rk4_step_median"] > 0 for r in err)


def load(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_forward_vs_scipy_quick(tmp_path):
    out = load("forward_vs_scipy").main(["--quick", "--json", str(tmp_path / "f.json")])
    codes = {r["code"] for r in out["rows"]}
    assert codes == {"gearjax", "numpy", "scipy"}
    # at equal RK4 steps the NumPy reference and gearjax agree (tests/test_reference.py has the tight check)
    errs = {r["code"]: r["error"] for r in out["rows"] if "RK4 dt=5us" in r["method"]}
    assert abs(errs["gearjax"] - errs["numpy"]) < 1e-6


@pytest.mark.slow
def test_work_precision_quick(tmp_path):
    out = load("work_precision").main(["--quick", "--json", str(tmp_path / "w.json")])
    assert out["rows"][0]["max_rel_error"] < 1e-9  # same solver and step as its reference in quick mode


@pytest.mark.slow
def test_batch_and_gradient_quick(tmp_path):
    out = load("batch_and_gradient").main(["--quick", "--json", str(tmp_path / "b.json")])
    assert [(r["batch"], r["form"]) for r in out["batch"]] == [(1, "fused"), (2, "fused"), (1, "by_stage"), (2, "by_stage")]
    assert out["ops"]["flops"] > 0 and out["ops"]["transcendentals"] > 0
    assert all(abs(g) > 0 for g in out["gradient"]["grad"])
    # forward and reverse mode differentiate the same discrete computation
    assert out["gradient"]["max_rel_diff_jacfwd_vs_grad"] < 1e-6


@pytest.mark.slow
def test_sweep_throughput_quick(tmp_path):
    out = load("sweep_throughput").main(["--quick", "--json", str(tmp_path / "s.json")])
    assert len(out["rows"]) == 4 and all(r["sims_per_s"] > 0 for r in out["rows"])
    assert out["rows"][1]["max_rel_diff_vs_sequential"] < 1e-9
    assert out["rows"][2]["max_rel_diff_vs_local"] < 1e-12
    assert out["rows"][3]["max_rel_diff_vs_local"] < 1e-12  # pinned workers
    assert all(len(c) == 1 for c in out["rows"][3]["worker_cores"])


@pytest.mark.slow
def test_calibration_time_quick(tmp_path):
    out = load("calibration_time").main(["--quick", "--json", str(tmp_path / "c.json")])
    assert out["iterations"] >= 1 and out["fit_s"] > 0 and set(out["values"]) == {"mesh_damping_ratio", "stiffness_density_n_per_mm_um_1", "wear_ratio_1"}


@pytest.mark.slow
def test_derivative_forms_quick(tmp_path):
    out = load("derivative_forms").main(["--quick", "--json", str(tmp_path / "d.json")])
    assert {(r["form"], r["mode"]) for r in out["rows"]} == {
        (f, m) for f in ("segment", "autodiff") for m in ("forward", "jacfwd", "grad")}
    # the two forms of the EHL derivative differentiate the same function
    assert all(r["max_rel_diff_vs_autodiff"] < 1e-9 for r in out["rows"])


@pytest.mark.slow
def test_forward_breakdown_quick(tmp_path):
    from gearjax.model import friction

    before = {k: getattr(friction, k) for k in ("fast_log", "xu_kahraman_mu_of", "tanh_quotient", "jnp")}
    loads = friction.XuKahramanEHL.segment_loads
    out = load("forward_breakdown").main(["--quick", "--json", str(tmp_path / "fb.json")])
    for rows in (out["one_trajectory"], out["batch_rows"]):
        names = [r["variant"] for r in rows]
        assert names == ["ehl", "ehl_logs_free", "ehl_exps_free", "constant_mu", "constant_mu_sign_free",
                         "zero_loads", "no_friction", "ConstantFriction"]
        kern = {r["variant"]: r["loop_kernels"] for r in rows}
        # the stand-ins keep the step's kernels; only removing the loads (and friction) removes kernels
        assert len({kern[n] for n in names[:5]}) == 1
        assert kern["zero_loads"] < kern["ehl"] and kern["no_friction"] < kern["zero_loads"]
        assert all(r["us"] > 0 for r in rows)
    # the stand-ins are gone afterwards: the library is as it was
    assert {k: getattr(friction, k) for k in before} == before
    assert friction.XuKahramanEHL.segment_loads is loads


@pytest.mark.slow
def test_harmonics_vs_scipy_quick(tmp_path):
    out = load("harmonics_vs_scipy").main(["--quick", "--json", str(tmp_path / "h.json")])
    rows = {(r["code"], r["method"]): r for r in out["rows"]}
    assert set(rows) == {("gearjax", "RK4 dt=2.5us"), ("gearjax", "RK4 dt=5us"), ("numpy", "RK4 dt=5us"),
                         ("scipy", "DOP853 rtol=0.0001")}
    # the same RK4 in NumPy and in gearjax reads the same harmonics (the reference's own code path)
    assert abs(rows[("numpy", "RK4 dt=5us")]["error"] - rows[("gearjax", "RK4 dt=5us")]["error"]) < 1e-6
    assert all(r["x_gearjax_equal_accuracy"] > 0 for r in out["rows"])
    assert np.all(np.asarray(out["reference_harmonics"]) > 0)
    # the fit-free ratio compares with a gearjax row at least as accurate, or says it could not
    for r in out["rows"]:
        base = rows[("gearjax", r["cheapest_as_accurate"])]
        assert r["x_cheapest_as_accurate"] == pytest.approx(r["s_per_simulated_s"] / base["s_per_simulated_s"])
        assert (base["error"] <= r["error"] * (1 + 1e-9)) != r["gearjax_less_accurate"]


@pytest.mark.slow
def test_cli_startup_quick(tmp_path):
    out = tmp_path / "c.json"
    load("cli_startup").main(["--quick", "--json", str(out)])
    res = json.loads(out.read_text())
    assert set(res["runs_s"]) == {"cached first", "cached second"}
    assert len(res["second_over_first"]) == 1 and res["second_over_first"][0] > 0
    # --against: this checkout against itself, interleaved
    root = str(Path(__file__).resolve().parents[1])
    out2 = tmp_path / "c2.json"
    load("cli_startup").main(["--quick", "--against", root, "--json", str(out2)])
    res2 = json.loads(out2.read_text())
    assert set(res2["runs_s"]) == {"this", "against"} and res2["roots"]["against"] == root
    assert all(len(v["first"]) == len(v["second"]) == 1 and v["second_over_first"][0] > 0 for v in res2["runs_s"].values())


@pytest.mark.slow
def test_friction_accuracy_quick(tmp_path):
    out = load("friction_accuracy").main(["--quick", "--json", str(tmp_path / "fa.json")])
    assert [r["method"] for r in out["instantaneous"]][:2] == ["NumPy reference, 64 Gauss points", "gauss 2"]
    assert all(np.all(np.isfinite(r["F_f"])) for r in out["instantaneous"])
    assert {r["method"] for r in out["harmonics"]} == {"gauss 4", "nodes 8"}
    assert all(r["us_per_rk4_step"] > 0 for r in out["speed"])


@pytest.mark.slow
def test_mixed_friction_quick(tmp_path):
    out = load("mixed_friction").main(["--quick", "--json", str(tmp_path / "m.json")])
    assert [r["variant"] for r in out["rows"]] == ["ehl, S 0.07 um", "mixed, S 0.07 um", "ehl, S 0.4 um",
                                                   "mixed, S 0.4 um"]
    assert all(r["us_per_rk4_step"] > 0 for r in out["rows"])


@pytest.mark.slow
def test_aliasing_quick(tmp_path):
    out = load("aliasing").main(["--quick", "--json", str(tmp_path / "a.json")])
    assert set(out["cases"]) == {"50 kHz", "40 kHz", "100 kHz", "200 kHz", "50 kHz, FIR-decimated from 200 kHz",
                                 "50 kHz, gj.decimate from 200 kHz", "50 kHz, sensor_filter='sinc2'"}
    # every rate reads the same strong line (2x f_m1) to well within a per cent from the same run
    s1_2x = [c["lines_1s"][1] for c in out["cases"].values()]
    assert max(s1_2x) / min(s1_2x) - 1 < 0.01
    c = out["content"]
    assert c["h34_fm1_m_s2"] > 0 and c["largest_above_25khz_hz"] > 25e3
