"""Calibration on the recordings of a rig (`gearjax.workflows.rig`): the steady-state line
reader, the transfer path, the Jacobian against finite differences, recovery of known
parameters from model-made runs, prediction, the naive predictor, the manifest's errors,
and `gearjax calibrate --manifest` on two real PHM09 recordings."""

import copy
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax.model.simulate import frequencies
from gearjax.workflows import rig

ROOT = Path(__file__).resolve().parent.parent
PHM = ROOT.parent / "shared" / "data" / "phm09-helical"
CONFIG = ROOT / "calibration" / "configs" / "phm09_helical.toml"
needs_phm = pytest.mark.skipif(not PHM.is_dir(), reason=f"PHM09 recordings not found at {PHM}")


def test_steady_lines_exact_over_whole_periods_under_jit_and_vmap():
    fs, n = 5000.0, 1000  # 0.2 s: 2 periods of 10 Hz
    t = np.arange(n) / fs
    x = 1.0 * np.cos(2 * np.pi * 200 * t) + 1e-4 * np.cos(2 * np.pi * 210 * t + 0.3) + 0.5
    f = jnp.array([200.0, 210.0, 190.0])
    a = jax.jit(rig.steady_lines)(jnp.asarray(x), fs, f, 1000.0)
    np.testing.assert_allclose(np.asarray(a[:2]), [1.0, 1e-4], rtol=1e-9)
    assert float(a[2]) < 1e-12  # no leakage into the empty 190 Hz line
    # a window of the first 500 samples (one period of 10 Hz) reads the same
    np.testing.assert_allclose(np.asarray(rig.steady_lines(jnp.asarray(x), fs, f, 500.0)[:2]), [1.0, 1e-4], rtol=1e-9)
    xs = jnp.stack([jnp.asarray(x), 2 * jnp.asarray(x)])
    v = jax.vmap(lambda y: rig.steady_lines(y, fs, f, 1000.0))(xs)
    np.testing.assert_allclose(np.asarray(v[1]), 2 * np.asarray(a), rtol=1e-12, atol=1e-12)


def test_steady_phasors_give_amplitude_and_phase_under_jit():
    fs, n = 5000.0, 1000
    t = np.arange(n) / fs
    x = np.stack([0.7 * np.cos(2 * np.pi * 200 * t + 0.4) + 0.2, -3e-3 * np.sin(2 * np.pi * 210 * t)], axis=1)
    f = jnp.array([200.0, 210.0, 190.0])
    z = np.asarray(jax.jit(rig.steady_phasors)(jnp.asarray(x), fs, f, 1000.0))  # (3 lines, 2 signals)
    np.testing.assert_allclose(z[0, 0], 0.7 * np.exp(0.4j), rtol=1e-10)
    np.testing.assert_allclose(z[1, 1], 3e-3 * np.exp(0.5j * np.pi), rtol=1e-10)  # -sin = cos(. + pi/2)
    assert np.abs(z[2]).max() < 1e-12 and abs(z[1, 0]) < 1e-12 and abs(z[0, 1]) < 1e-12
    for d in range(2):
        np.testing.assert_allclose(np.abs(z[:2, d]), np.asarray(rig.steady_lines(jnp.asarray(x[:, d]), fs, f, 1000.0))[:2],
                                   rtol=1e-12, atol=1e-15)


def test_transfer_path_interpolates_in_log_frequency():
    tp = rig.TransferPath.spanning([100.0, 1000.0], n_knots=5, margin=1.0)
    np.testing.assert_allclose(tp.knots[[0, -1]], [100.0, 1000.0])
    f = np.array([100.0, 200.0, 550.0, 1000.0, 5000.0])
    W = tp.weights(f)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)
    g = 2.0 + 0.7 * np.log(tp.knots)  # linear in ln f: reproduced exactly inside, clamped beyond
    np.testing.assert_allclose(W[:4] @ g, 2.0 + 0.7 * np.log(f[:4]), rtol=1e-12)
    assert W[4] @ g == pytest.approx(g[-1])
    with pytest.raises(ValueError, match="n_knots"):
        rig.TransferPath.spanning([1.0, 2.0], n_knots=1)


CHANNELS = (rig.Channel("out", 1, {"y_g2": 1.0}),)


def _runs(gb, speeds, load="A"):
    """Runs with the lines of a measurement but placeholder amplitudes."""
    out = []
    for s in speeds:
        fm, fr = frequencies(gb, s * 2 * np.pi / 60)
        lines = []
        for st in (1, 2):
            for h in (1, 3):
                for sb in (-1, 0, 1):
                    f = h * float(fm[st - 1]) + sb * float(fr[st - 1])
                    lines.append(rig.Line(st, h, sb, 1.0, 1e-9, f))
        out.append(rig.Run(f"r{s}", "healthy", s / 60, load, float(s), 40.0, {"out": tuple(lines)}))
    return out


@pytest.fixture(scope="module")
def synthetic():
    """A small problem whose 'measured' lines are the model's own at known values:
    stiffness density 2 at 8 N/(mm um), load 15 N m, a transfer path linear in ln f."""
    from gearjax.files.gearbox_file import gearbox_from_dict, read_gearbox_file, set_values

    # without the file's helix-angle range: 3 + 3 contact pairs (the range tracks 4 + 4, which
    # are never all in contact at the file's 20 deg and cost a third more time)
    d = {k: v for k, v in read_gearbox_file(CONFIG).items() if k != "ranges"}
    gb, _ = gearbox_from_dict(set_values(d, {"runout_pinion_um_2": 5.0}))
    assert [s.n_pairs for s in gb.stages] == [3, 3]
    runs = _runs(gb, (1800.0, 2700.0))
    kw = dict(settings=gj.Settings(duration=0.105, settle=0.05, dt=1e-5), smoothness_db=3.0)
    truth_p = rig.RigProblem(gb, runs, CHANNELS, ("stiffness_density_n_per_mm_um_2",), {"A": (15.0, None, None)}, **kw)
    K = len(truth_p.transfer.knots)
    g = -5.0 + 0.5 * np.log(truth_p.transfer.knots / 1000.0)
    truth = np.concatenate([[truth_p._params[0].to_theta(8.0), np.log(15.0)], g])
    db, failed = truth_p.model_db(truth)
    assert not failed
    amp = iter(10 ** (db / 20))
    measured = [dataclasses.replace(r, lines={"out": tuple(dataclasses.replace(ln, amplitude=float(next(amp)))
                                                          for ln in r.lines["out"])}) for r in runs]
    p = rig.RigProblem(gb, measured, CHANNELS, ("stiffness_density_n_per_mm_um_2",), {"A": (25.0, None, None)},
                       transfer=truth_p.transfer, **kw)
    return p, truth, K


# The step of the log-load column: with EHL friction the lines have a kink in the load
# 5e-6 below this point in ln T (1800 rpm, 11.1 N m): on the stage-2 1x lower sideband
# d ln A / d ln T is 0.01521 below it and 0.01351 above it (differences at 2e-6 steps), so
# central differences at steps 1e-4 and 1e-5 give 0.1244 and 0.1214 (in the residual's
# units), at 1e-6 0.11732, which is jax.jacfwd's value to 5 digits (and so on every line).
# With constant friction, or at 2700 rpm, every step agrees. What switches there is not
# located yet.
STEPS = (1e-5, 1e-6, 1e-5, 1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("i", [0, 1, 2, 3], ids=["stiffness", "log-load", "knot-0", "knot-1"])
def test_jacobian_matches_finite_differences(synthetic, i):
    p, truth, K = synthetic
    th = truth + np.concatenate([[0.2, -0.3], 0.1 * np.ones(K)])
    _, J = p.residuals_and_jacobian(th)
    e = np.zeros_like(th)
    e[i] = STEPS[i]
    fd = (p.residuals_and_jacobian(th + e, False)[0] - p.residuals_and_jacobian(th - e, False)[0]) / (2 * STEPS[i])
    np.testing.assert_allclose(J[:, i], fd, rtol=2e-4, atol=2e-4 * np.abs(fd).max())


@pytest.mark.slow
def test_bearing_force_phasors_give_the_channel_lines(synthetic):
    """The channel's line is abs of its force weights times the bearing-force phasors, and
    another weighting reads another mix without a new simulation."""
    from gearjax.model.gearbox import TRANSLATION_NAMES

    p, truth, K = synthetic
    Z = p.bearing_force_phasors(truth)
    assert Z.shape == (len(p.sim_keys), 12, len(p.specs)) and np.iscomplexobj(Z)
    la, failed = p._log_amplitudes(truth)
    assert not bool(failed)
    Zt = Z[p.sim_index, :, p.spec_index]  # (targets, 12)
    mix = np.abs(np.sum(Zt * p._Wc[p.channel_index], axis=1))
    np.testing.assert_allclose(mix, np.exp(np.asarray(la)), rtol=1e-9)
    # another component (x, off the line of action) reads other lines
    w = np.zeros(12)
    w[TRANSLATION_NAMES.index("x_g2")] = 1.0
    assert np.max(np.abs(np.log(np.abs(Zt @ w)) - np.asarray(la))) > 1e-3


@pytest.mark.slow
def test_fit_recovers_known_values_and_predicts_its_own_lines(synthetic):
    p, truth, K = synthetic
    res = rig.fit_rig(p, max_iter=15, progress=False)
    assert res.values["stiffness_density_n_per_mm_um_2"] == pytest.approx(8.0, rel=1e-3)
    assert res.values["load_nm[A]"] == pytest.approx(15.0, rel=1e-3)
    np.testing.assert_allclose(res.transfer_db[0], rig.DB * truth[2:], atol=0.05)
    assert res.rms_db(p) < 0.01
    assert all(res.determined.values())
    # predicting the fitted runs from the fitted values gives the fit's own amplitudes
    _, pred = rig.predict(p, res.theta, p.runs)
    np.testing.assert_allclose(pred, res.model, rtol=1e-9)
    # a 'fault' run whose lines are all 6 dB up becomes the healthy model's lines 6 dB up
    up = [dataclasses.replace(r, case="fault", lines={"out": tuple(dataclasses.replace(ln, amplitude=2 * ln.amplitude)
                                                                  for ln in r.lines["out"])}) for r in p.runs]
    rel = rig.relative_runs(p, res, up, p.runs)
    got = np.array([ln.amplitude for r in rel for ln in r.lines["out"]])
    np.testing.assert_allclose(got, 2 * res.model, rtol=1e-9)
    with pytest.raises(ValueError, match="load classes \\['B'\\] were not fitted"):
        rig.predict(p, res.theta, [dataclasses.replace(p.runs[0], load="B")])
    # the prediction's spread on the fitted runs themselves: s^2 (1 + h_i), h_i the leverage
    # of line i, which lies in [0, 1] and sums to at most the number of coordinates only if
    # the model's Jacobian and the fit's covariance belong together; an exact fit leaves no
    # misfit, so s is the line uncertainty
    s, sd = rig.prediction_sd_db(p, res, p.runs)
    assert s == pytest.approx(p.uncertainty_db)
    h = (sd / s) ** 2 - 1.0
    n = p.n_sim + p.n_transfer
    assert np.all(h > 0) and np.all(h <= 1.0 + 1e-9)
    assert p.n_sim < h.sum() <= n + 1e-9
    rep = rig.holdout_report(p, res, p.runs)
    assert rep["within_2sd"] == 1.0 and rep["fit_residual_sd_db"] == pytest.approx(s)
    np.testing.assert_allclose([ln["sd_db"] for ln in rep["lines"]], sd, rtol=1e-12)
    with pytest.raises(ValueError, match="load classes \\['B'\\] were not fitted"):
        rig.prediction_sd_db(p, res, [dataclasses.replace(p.runs[0], load="B")])
    # an exact fit's standard errors are those at the line uncertainty
    assert res.residual_sd_db == pytest.approx(p.uncertainty_db)
    assert res.std_errors == res.std_errors_at_uncertainty
    # a misfit of known size: the targets moved by a zero-mean pattern of about 4 dB. The
    # residual sd is that pattern's, and the standard errors those of the Jacobian with its
    # line rows divided by s / sigma (a normal-equations inverse here, not the SVD of
    # `calibrate.covariance`); the priors keep their weight, so each physical standard
    # error grows by at most s / sigma
    off = copy.copy(p)
    det = ~p.upper
    d = 4.0 * np.where(np.arange(len(p.ref_db)) % 2 == 0, 1.0, -1.0)
    off.ref_db = p.ref_db + d
    r, J = off.residuals_and_jacobian(res.theta)
    mis = rig._result(off, res.theta, r, J, [], 0)
    resid = res.residuals_db - d
    n = p.n_sim + p.n_transfer
    s_want = np.sqrt(np.sum(resid[det] ** 2) / (det.sum() - n))
    assert s_want > 3.0 * p.uncertainty_db and mis.residual_sd_db == pytest.approx(s_want, rel=1e-9)
    scale = s_want / p.uncertainty_db
    Js = J.copy()
    Js[:len(p.ref_db)] /= scale
    cov = np.linalg.inv(Js.T @ Js)
    np.testing.assert_allclose(mis.transfer_se_db[0], rig.DB * np.sqrt(np.diag(cov))[p.n_sim:], rtol=1e-6)
    for k, se in mis.std_errors.items():
        at = mis.std_errors_at_uncertainty[k]
        assert at * (1 + 1e-6) < se <= scale * at * (1 + 1e-9), k
    assert "standard errors for the residual sd" in mis.message
    bare = dataclasses.replace(res, covariance=None)
    with pytest.raises(ValueError, match="covariance is None"):
        rig.prediction_sd_db(p, bare, p.runs)
    rep = rig.holdout_report(p, bare, p.runs)
    assert np.isnan(rep["within_2sd"]) and np.isnan(rep["fit_residual_sd_db"]) and np.isfinite(rep["rms_db"])


@pytest.mark.slow
@pytest.mark.parametrize("i", [0, 2], ids=["stiffness", "knot-0"])
def test_model_db_jacobian_matches_finite_differences(synthetic, i):
    p, truth, K = synthetic
    th = truth + np.concatenate([[0.2, -0.3], 0.1 * np.ones(K)])
    J = p.model_db_jacobian(th)
    e = np.zeros_like(th)
    e[i] = 1e-5
    fd = (p.model_db(th + e)[0] - p.model_db(th - e)[0]) / 2e-5
    np.testing.assert_allclose(J[:, i], fd, rtol=2e-4, atol=2e-4 * np.abs(fd).max())


@pytest.mark.slow
def test_a_step_whose_tangents_overflow_is_refused(synthetic, monkeypatch):
    """A step whose residuals are finite but whose Jacobian is not (a simulation tangent
    that overflowed, on the edge of stability or of contact loss) is refused and a shorter
    one taken: the fit still reaches the known values. Here the Jacobian at the first
    accepted step is made NaN; before the refusal the fit stopped at that step."""
    p, truth, K = synthetic
    orig, calls = p.residuals_and_jacobian, []

    def poisoned(th, jacobian=True):
        r, J = orig(th, jacobian)
        if jacobian:
            calls.append(np.array(th))
            if len(calls) == 2:
                J = np.full_like(J, np.nan)
        return r, J

    monkeypatch.setattr(p, "residuals_and_jacobian", poisoned)
    res = rig.fit_rig(p, max_iter=15, progress=False)
    assert len(calls) > 3
    assert res.values["stiffness_density_n_per_mm_um_2"] == pytest.approx(8.0, rel=1e-3)
    assert res.values["load_nm[A]"] == pytest.approx(15.0, rel=1e-3)


@pytest.mark.slow
def test_start_grid_finds_the_helix_angle_a_local_fit_misses():
    """An unknown helix angle (stage 2, range 10-35 deg in the gearbox file): the loss has
    several minima, the start grid's best cell holds the true 27 deg, the fit from there
    recovers it, and the Jacobian's helix column matches finite differences."""
    from gearjax.files.gearbox_file import gearbox_from_dict, read_gearbox_file

    d = read_gearbox_file(CONFIG)
    d["ranges"] = {"helix_angle_deg_2": [10.0, 35.0]}
    d["stage"][1]["runout_pinion_um"] = 5.0
    gb, _ = gearbox_from_dict(d)
    runs = _runs(gb, (1800.0, 2700.0))
    kw = dict(settings=gj.Settings(duration=0.105, settle=0.05, dt=1e-5), fit_loads=False, load_values={"A": 15.0})
    names = ("helix_angle_deg_2",)
    tp = rig.RigProblem(gb, runs, CHANNELS, names, **kw)
    g = -5.0 + 0.5 * np.log(tp.transfer.knots / 1000.0)
    db, failed = tp.model_db(np.concatenate([[tp._params[0].to_theta(27.0)], g]))
    assert not failed
    amp = iter(10 ** (db / 20))
    measured = [dataclasses.replace(r, lines={"out": tuple(dataclasses.replace(ln, amplitude=float(next(amp)))
                                                          for ln in r.lines["out"])}) for r in runs]
    p = rig.RigProblem(gb, measured, CHANNELS, names, transfer=tp.transfer, **kw)
    res = rig.fit_rig(p, max_iter=12, start_grid={"helix_angle_deg_2": 10}, progress=False)
    v, loss = res.grid["values"][:, 0], res.grid["loss"]
    np.testing.assert_allclose(v, 10.0 + 2.5 * (np.arange(10) + 0.5))
    assert v[np.argmin(loss)] == pytest.approx(26.25)
    interior_minima = np.sum((loss[1:-1] < loss[:-2]) & (loss[1:-1] < loss[2:]))
    assert interior_minima >= 2  # more than one basin: a local fit from the wrong one would stay there
    assert res.values["helix_angle_deg_2"] == pytest.approx(27.0, abs=1e-3)
    assert res.rms_db(p) < 0.01 and res.determined["helix_angle_deg_2"]
    th = res.theta.copy()
    th[0] = p._params[0].to_theta(25.5)
    _, J = p.residuals_and_jacobian(th)
    e = np.zeros_like(th)
    e[0] = 1e-5
    fd = (p.residuals_and_jacobian(th + e, False)[0] - p.residuals_and_jacobian(th - e, False)[0]) / 2e-5
    np.testing.assert_allclose(J[:, 0], fd, rtol=2e-4, atol=2e-4 * np.abs(fd).max())
    with pytest.raises(ValueError, match="fitted on a log scale"):
        rig.grid_start(rig.RigProblem(gb, measured, CHANNELS, ("mesh_damping_ratio",), **kw),
                       {"mesh_damping_ratio": 4})


def test_naive_predictor_takes_the_nearest_fitted_speed_of_the_same_load():
    def run(speed, load, a):
        return rig.Run("f", "healthy", speed, load, speed * 60, 40.0, {"out": (rig.Line(1, 1, 0, a, 1e-3, 10 * speed),)})

    fitted = [run(30, "A", 1.0), run(50, "A", 2.0), run(40, "B", 7.0)]
    naive = rig.naive_prediction(fitted, [run(45, "A", 9.0), run(35, "A", 9.0), run(30, "B", 9.0)], CHANNELS)
    assert [float(x[0]) for x in naive] == [2.0, 1.0, 7.0]


def test_window_shorter_than_a_revolution_is_an_error():
    gb, _ = gj.load_gearbox(CONFIG)
    with pytest.raises(ValueError, match="Settings.duration = 0.05 s .* intermediate shaft"):
        rig.RigProblem(gb, _runs(gb, (1800.0,)), CHANNELS, ("mesh_damping_ratio",), {"A": (10.0, None, None)},
                       settings=gj.Settings(duration=0.05))
    with pytest.raises(ValueError, match="load class 'A' .* no start value"):
        rig.RigProblem(gb, _runs(gb, (1800.0,)), CHANNELS, ("mesh_damping_ratio",), {})


def _manifest(tmp_path, body, runs=()):
    text = f'gearbox = "{CONFIG}"\ndata = "{PHM}"\nfs_hz = 66666.67\ntach_channel = 2\nppr = 10\n' + body
    for f, s in runs:
        text += f'\n[[run]]\nfile = "{f}"\nspeed_hz = {s}\nload = "High"\n'
    p = tmp_path / "runs.toml"
    p.write_text(text)
    return p


CH = '[channel.out]\ncolumn = 1\nforce = { y_g2 = 1.0 }\n[load.High]\nstart_nm = 25.0\nprior_nm = [25.0, 15.0]\n'


@needs_phm
@pytest.mark.parametrize("body, runs, match", [
    (CH + "speed = 3\n", [("helical_1_30hz_High_1.zip", 30)], "unknown keys"),
    (CH, [("helical_9_30hz_High_1.zip", 30)], "'helical_9_30hz_High_1.zip' is not in"),
    (CH.replace("y_g2", "y_q2"), [("helical_1_30hz_High_1.zip", 30)], "force names 'y_q2'"),
    (CH.replace("[load.High]", "[load.Big]"), [("helical_1_30hz_High_1.zip", 30)], "load = 'High' is not a"),
    (CH, [], r"no \[\[run\]\] entries"),
    (CH + "[prior]\nmesh_damping_ratio = [0.05, -1]\n", [("helical_1_30hz_High_1.zip", 30)], "sd > 0"),
])
def test_manifest_errors_name_the_key(tmp_path, body, runs, match):
    with pytest.raises(rig.ManifestError, match=match):
        rig.load_manifest(_manifest(tmp_path, body, runs))


@needs_phm
@pytest.mark.slow
def test_cli_manifest_fit_holdout_and_fitted_config(tmp_path, capsys):
    from gearjax.cli import main

    man = _manifest(tmp_path, CH, [("helical_1_30hz_High_1.zip", 30), ("helical_1_50hz_High_1.zip", 50)])
    out, js = tmp_path / "fitted.toml", tmp_path / "fit.json"
    main(["calibrate", "--manifest", str(man), "--fit", "mesh_damping_ratio,helix_angle_deg", "--max-iter", "2",
          "--start-grid", "helix_angle_deg=3", "--holdout", "speed=50", "--out-config", str(out), "--json", str(js),
          "--no-progress"])
    text = capsys.readouterr().out
    assert "held out speed = 50.0: RMS prediction error" in text
    rep = json.loads(js.read_text())
    grid = rep["start_grid"]  # 3 helix angles at the centres of thirds of the file's range, 10-35 deg
    np.testing.assert_allclose(np.array(grid["values"])[:, 0], 10.0 + 25.0 * (np.arange(3) + 0.5) / 3)
    best = grid["values"][int(np.argmin(grid["loss"]))][0]
    assert f"start grid: helix_angle_deg = {best:.4g} of 3 points has the least loss" in text
    value = rep["parameters"]["mesh_damping_ratio"]["value"]
    helix = rep["parameters"]["helix_angle_deg"]["value"]
    assert 10.0 < helix < 35.0
    # a real recording leaves more misfit than the 1 dB line uncertainty: the standard
    # errors are those for the residual sd, and the ones at 1 dB come with them
    assert rep["residual_sd_db"] > rep["uncertainty_db"] == 1.0
    assert f"standard errors for the fit's residual sd {rep['residual_sd_db']:.2f} dB" in text
    ratio = {n: rep["parameters"][n]["std_error"] / rep["parameters"][n]["std_error_at_uncertainty"]
             for n in ("mesh_damping_ratio", "helix_angle_deg")}
    assert all(1.0 <= r <= rep["residual_sd_db"] * (1 + 1e-9) for r in ratio.values()), ratio
    assert max(ratio.values()) > 1.0 + 0.5 * (rep["residual_sd_db"] - 1.0), ratio  # the data, not a prior, hold one
    assert rep["holdout"]["n_lines"] > 0 and np.isfinite(rep["holdout"]["rms_db"])
    gb, _ = gj.load_gearbox(out)  # the fitted file loads and carries the fitted values and the ranges
    assert float(gb.stages[0].damping_ratio) == pytest.approx(value, rel=1e-9)
    assert np.degrees(float(gb.stages[1].beta)) == pytest.approx(helix, rel=1e-9)
    assert gb.ranges == (("helix_angle_deg", 10.0, 35.0),)
    with pytest.raises(SystemExit, match="holdout speed=45: no run"):
        main(["calibrate", "--manifest", str(man), "--fit", "mesh_damping_ratio", "--holdout", "speed=45"])
    with pytest.raises(SystemExit, match="not both"):
        main(["calibrate", "--manifest", str(man), "--targets", "x.json", "--fit", "mesh_damping_ratio"])
    with pytest.raises(SystemExit, match="face_width_mm_2 is fitted within a range, and none is given"):
        main(["calibrate", "--manifest", str(man), "--fit", "face_width_mm_2", "--no-progress"])
    with pytest.raises(SystemExit, match="--start-grid 'mesh_damping_ratio=x': expected NAME=N"):
        main(["calibrate", "--manifest", str(man), "--fit", "mesh_damping_ratio", "--start-grid",
              "mesh_damping_ratio=x", "--no-progress"])
