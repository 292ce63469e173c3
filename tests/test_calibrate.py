"""Calibration: synthetic recovery, Jacobian vs finite differences, errors."""

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax._progress import progress_bar
from gearjax.files.targets import targets_from_rows
from gearjax.workflows.calibrate import Problem, _fit_one, covariance, fit, fitted_parameters, information

D, W = "mesh_damping_ratio", "wear_ratio_1"
K1, K2 = "stiffness_density_n_per_mm_um_1", "stiffness_density_n_per_mm_um_2"
K0 = [gj.parameters.get(k).value(*gj.load_gearbox()) for k in (K1, K2)]  # the thesis gearbox's (ISO 6336)
TRUTH = {D: 0.065, K1: 1.06 * K0[0], K2: 0.95 * K0[1], W: 0.03}
ALL = ",".join(TRUTH)
SIGMA_DB = 20 * np.log10(1.03)  # 3 % multiplicative noise


def table(sidebands=(0,), speeds=(1485.0, 1200.0), harmonics=(1, 2, 3)):
    rows = [{"speed_rpm": sp, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": st, "harmonic": h, "sideband": sb,
             "amplitude": 1.0, "uncertainty_db": SIGMA_DB}
            for sp in speeds for st in (1, 2) for h in harmonics for sb in sidebands]
    return targets_from_rows(rows, "synthetic")


# The second speed puts 3x f_m1 (10.4 kHz) on the stage-1 mesh mode (10.5 kHz; `gj.modes`, FRF), the only
# place where the mesh damping shows in the 1x-3x lines; see test_damping_needs_a_resonance.
SPEEDS = (1485.0, 3590.0)


@pytest.fixture(scope="module")
def synthetic(thesis):
    """Targets made by the model at TRUTH, with 3 % multiplicative noise (fixed seed)."""
    gb, _ = thesis
    t0 = table(sidebands=(-1, 0, 1), speeds=SPEEDS)
    p = Problem(gb, t0, ALL)
    th = p.theta_of(TRUTH)
    a = np.asarray(jax.jit(p.amplitudes)(th)[0])
    noise = np.exp(np.random.default_rng(0).normal(0.0, np.log(1.03), a.size))
    return Problem(gb, dataclasses.replace(t0, amplitude=a * noise), ALL)


@pytest.mark.slow
def test_synthetic_recovery_from_the_default_start(synthetic, thesis):
    """The acceptance case: 1x-3x harmonics and +-1 sidebands of both stages at two speeds,
    3 % noise, from the default gearbox. Measured: damping 0.0683 (truth 0.065), stiffness
    1.060 / 0.963 (1.06 / 0.95), wear 3.113 % (3 %), loss 0.674 (the truth's 1.886), 9
    Levenberg-Marquardt iterations in all (damping held first, `fit`'s `hold_first`), the
    fit 39 s on the 2-core machine (warm compilation cache).

    For a uniformly worn gearbox the model's +-f_r lines are mostly Hann leakage of the
    harmonics (no tooth-to-tooth variation): all 24 sideband targets lie below twice the
    leakage envelope of their harmonic and enter as upper bounds (calibrate module
    docstring)."""
    sb = synthetic.targets.sideband != 0
    assert not np.any(synthetic.upper[~sb])
    assert np.mean(synthetic.upper[sb]) > 0.9
    res = fit(synthetic, progress=False, max_iter=25)
    v, se = res.values, res.std_errors
    assert abs(v[D] / TRUTH[D] - 1) < 0.10
    assert abs(v[K1] / TRUTH[K1] - 1) < 0.05
    assert abs(v[K2] / TRUTH[K2] - 1) < 0.05
    assert abs(v[W] - TRUTH[W]) < 0.005  # fraction of L_CD
    for n in TRUTH:  # the reported standard errors cover the truth (2 sigma)
        assert abs(v[n] - TRUTH[n]) <= 2 * se[n], (n, v[n], se[n])
    assert res.identifiable
    up = res.upper
    assert res.residuals_db.shape == (36,) and np.all(np.abs(res.residuals_db[~up]) < 5 * SIGMA_DB)
    assert np.all(res.residuals_db[up] < 5 * SIGMA_DB)  # the undetected sidebands respect their bounds
    # the fit ends at least as low as the truth's own loss (the noise puts the truth above
    # the minimum): it found the truth's basin, not a local minimum above it
    r_truth = np.asarray(jax.jit(synthetic.residuals)(synthetic.theta_of(TRUTH)))
    assert res.history[-1] <= 0.5 * float(r_truth @ r_truth) and res.history[-1] < res.history[0]


def test_covariance_keeps_its_precision_for_nearly_collinear_columns():
    """Two coordinates the lines see almost alike (columns 1e-7 apart in angle) and columns
    1e8 apart in scale: the Gauss-Newton covariance equals the exact (J^T J)^-1 of a J built
    with a known one to 1e-7 (measured 2.7e-10). Inverting J^T J by its eigenvalues, which
    squares J's condition number, was 6 % off here. An unseen direction gets an enormous
    variance, not a NaN, and a non-finite entry is an error that names its column."""
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(40, 3)))
    R = np.array([[1.0, 1.0, 0.2], [0.0, 1e-7, 0.1], [0.0, 0.0, 0.8]])
    D = np.array([1e4, 1.0, 1e-4])
    J = Q @ R * D  # J^T J = D R^T R D: its inverse is known exactly
    Ri = np.linalg.inv(R)
    exact = Ri @ Ri.T / np.outer(D, D)
    cond, cov = covariance(J)
    np.testing.assert_allclose(np.diag(cov), np.diag(exact), rtol=1e-7)
    np.testing.assert_allclose(cov, exact, rtol=1e-7, atol=1e-7 * np.abs(exact).max())
    s = np.linalg.svd(J, compute_uv=False)
    assert cond == pytest.approx((s[0] / s[-1]) ** 2, rel=1e-9) and cond > 1e20
    _, cov0 = covariance(np.column_stack([J[:, :2], np.zeros(40)]))
    assert np.all(np.isfinite(cov0)) and cov0[2, 2] > 1e200
    assert covariance(np.zeros((40, 2)))[0] == 1e300  # nothing seen: the cap, not 0
    # columns 1e200 and 1e-200 (a tangent through an overflowing exp, a parameter at its
    # limit): no overflow, finite values, the unseen one at the cap
    huge = J * np.array([1e196, 1.0, 1e-196])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c, cv = covariance(huge)
    assert c == 1e300 and np.all(np.isfinite(cv)) and cv[2, 2] == 1e300
    bad = J.copy()
    bad[5, 1] = np.nan
    with pytest.raises(RuntimeError, match="not finite in the column\\(s\\) of b"):
        covariance(bad, ("a", "b", "c"))


@pytest.mark.slow
def test_damping_needs_a_resonance(thesis):
    """Away from a mesh resonance the 1x-3x lines hardly depend on the mesh damping (under
    0.10 dB per e-fold at 1200-1560 rpm): with targets at 1485 and 1200 rpm the
    information matrix at the truth leaves damping undetermined (standard error over a
    factor 1.65) while stiffness and wear are determined, and `information` says so."""
    gb, _ = thesis
    p = Problem(gb, table(speeds=(1485.0, 1200.0)), ALL)
    info = information(p, p.theta_of(TRUTH))
    assert info.undetermined() == [D] and not info.identifiable
    assert info.std_errors[D] > TRUTH[D]
    assert info.std_errors[W] < 0.002 and info.std_errors[K1] < 0.03 * K0[0]  # 0.03 of the ISO value


@pytest.mark.slow
def test_jacobian_matches_finite_differences(synthetic):
    p = synthetic
    th = p.theta0()
    J = np.asarray(jax.jit(jax.jacfwd(p.residuals))(th))
    rf = jax.jit(p.residuals)
    for i, n in enumerate(p.names):
        e = jnp.zeros(len(th)).at[i].set(1e-4)
        fd = (np.asarray(rf(th + e)) - np.asarray(rf(th - e))) / 2e-4
        assert np.linalg.norm(J[:, i] - fd) < 1e-2 * np.linalg.norm(fd), n


def test_calibration_input_errors(thesis):
    gb, _ = thesis
    with pytest.raises(ValueError, match="unknown parameter 'spring'"):
        fitted_parameters(f"{D},spring")
    with pytest.raises(ValueError, match="speed_rpm cannot be fitted"):
        fitted_parameters("speed_rpm")
    assert fitted_parameters(f"{K1}, {K2},{W},{K1}") == (K1, K2, W)
    with pytest.raises(ValueError, match="harmonic 20 of stage 1 at .* is above the simulation's Nyquist"):
        Problem(gb, table(harmonics=(20,)), D)
    Problem(gb, table(harmonics=(20,)), D, gj.Settings(fs=2e5))  # at 1/dt the 20th harmonic (28.7 kHz) is in band
    # a sideband order far outside the spectrum: named before any simulation
    with pytest.raises(ValueError, match=r"target 1: sideband -1000 of harmonic 1 of stage 1 falls at -\d+ Hz, outside the "
                       r"simulated band"):
        Problem(gb, table(sidebands=(-1000,), harmonics=(1,)), D)
    with pytest.raises(ValueError, match="prior on 'wear_ratio_1', which is not fitted"):
        Problem(gb, table(), D, priors={W: (0.0, 0.01)})
    with pytest.raises(ValueError, match="method = 'sgd' is not known"):
        fit(Problem(gb, table(), D), method="sgd")
    with pytest.raises(ValueError, match="starts = 0: must be an integer >= 1"):
        fit(Problem(gb, table(), D), starts=0)
    with pytest.raises(ValueError, match="detect_ratio = 0.5"):
        Problem(gb, table(), D, detect_ratio=0.5)
    # a breakage severity on a healthy stage means the gearbox file's default breakage
    # (rectangular, pinion, tooth 0), in a fit as in a sweep; its fit starts at 1 %
    p = Problem(gb, table(), "breakage_severity_1")
    br = p.model(p.theta0()).stages[0].breakage
    assert (br.mode, br.gear, br.tooth) == ("rectangular", "pinion", 0)
    assert float(br.severity) == pytest.approx(0.01)


def test_non_detections_are_one_sided(thesis):
    """A target under detect_ratio x its floor is an upper bound: no residual while the model
    stays below the bound, the dB excess above it otherwise; detected targets are two sided."""
    gb, _ = thesis
    rows = [{"speed_rpm": 1485.0, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": 1, "harmonic": 1, "sideband": 0,
             "amplitude": 1.0, "floor": 0.01},
            {"speed_rpm": 1485.0, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": 2, "harmonic": 1, "sideband": 0,
             "amplitude": 0.015, "floor": 0.01}]
    t = targets_from_rows(rows)

    class Fixed(Problem):
        model_a = None

        def amplitudes(self, theta, adjoint="forward"):
            return jnp.asarray(self.model_a), jnp.asarray(False)

    p = Fixed(gb, t, D, detect_ratio=2.0)
    assert list(p.upper) == [False, True] and p.bound[1] == pytest.approx(0.02)
    p.model_a = [2.0, 0.01]  # the undetected line under its bound: no residual
    assert np.allclose(p.residuals(p.theta0()), [20 * np.log10(2.0), 0.0])
    p.model_a = [1.0, 0.2]  # 20 dB above the bound
    assert np.allclose(p.residuals(p.theta0()), [0.0, 20.0])
    # marked upper bounds: at detect_ratio 1 a target at its floor is still one (a report's
    # line below its floor), and one without a floor is bounded by its amplitude
    rows[1] |= {"amplitude": 0.01, "upper_bound": True}
    rows.append(rows[0] | {"stage": 2, "harmonic": 2, "amplitude": 0.3, "upper_bound": True})
    del rows[2]["floor"]
    p = Fixed(gb, targets_from_rows(rows), D, detect_ratio=1.0)
    assert list(p.upper) == [False, True, True] and np.allclose(p.bound[1:], [0.01, 0.3])
    p.model_a = [1.0, 0.001, 3.0]
    assert np.allclose(p.residuals(p.theta0()), [0.0, 0.0, 20.0])


@pytest.mark.slow
def test_multistart_keeps_the_best(thesis):
    gb, _ = thesis
    t0 = table(speeds=(1485.0,), harmonics=(1,))
    p = Problem(gb, t0, D)
    a = np.asarray(jax.jit(p.amplitudes)(jnp.array([np.log(0.065)]))[0])
    p = Problem(gb, dataclasses.replace(t0, amplitude=a), D)
    res = fit(p, starts=3, max_iter=3, progress=False, spread=0.5)
    assert len(res.starts) == 3 and res.loss == min(res.starts)
    assert "best of 3 starts" in res.message


@pytest.mark.slow
@pytest.mark.parametrize("method", ["adam", "lbfgs"])
def test_optax_methods_lower_the_loss(thesis, method):
    """The optax path (reverse-mode gradient) on a one-parameter problem: damping from 0.05
    towards targets made at 0.065, one speed, 1x-3x harmonics of both stages."""
    gb, _ = thesis
    t0 = table(speeds=(1485.0,))
    p = Problem(gb, t0, D)
    a = np.asarray(jax.jit(p.amplitudes)(jnp.array([np.log(0.065)]))[0])
    p = Problem(gb, dataclasses.replace(t0, amplitude=a), D)
    res = fit(p, method=method, max_iter=2, learning_rate=0.1, progress=False)
    assert len(res.history) >= 2 and all(np.isfinite(res.history))
    assert res.loss < res.history[0]
    assert abs(res.values[D] - 0.065) < abs(0.05 - 0.065)


@pytest.mark.slow
def test_cli_calibrate(tmp_path, capsys):
    """`gearjax calibrate` end to end on a CSV target file (short runs: the plumbing, not the fit)."""
    import json

    from gearjax.cli import main

    f = tmp_path / "t.csv"
    f.write_text("speed_rpm,load_nm,oil_temp_c,stage,harmonic,sideband,amplitude,uncertainty_db\n"
                 "1485,316,60,1,1,0,3.0,0.5\n1485,316,60,1,2,0,1.1,0.5\n1485,316,60,2,1,0,0.37,0.5\n")
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    main(["calibrate", "--targets", str(f), "--fit", f"{D},sensor_gain", "--max-iter", "1", "--duration", "0.01",
          "--settle", "0.005", "--json", str(out), "--plot", str(png), "--no-progress"])
    text = capsys.readouterr().out
    assert "sensor_gain" in text and "resid dB" in text
    rep = json.loads(out.read_text())
    assert set(rep["parameters"]) == {D, "sensor_gain"} and len(rep["targets"]) == 3
    assert all(r["fitted"] > 0 for r in rep["targets"])
    assert png.stat().st_size > 10000
    with pytest.raises(SystemExit, match="unknown parameter 'spring'"):
        main(["calibrate", "--targets", str(f), "--fit", "spring"])
    f.write_text("speed_rpm,stage\n1485,1\n")
    with pytest.raises(SystemExit, match="CSV header lacks"):
        main(["calibrate", "--targets", str(f), "--fit", D])


def _log_linear_problem(gb, names, priors=None):
    """A problem whose amplitudes are a cheap log-linear function of the mesh damping and the
    stage-1 stiffness read from the gearbox (no simulation), with targets made at
    damping 0.065, stiffness x 1.06."""
    t0 = table(speeds=(1485.0,))
    ka = np.linspace(0.5, 1.5, len(t0))
    kb = np.linspace(-1.0, 2.0, len(t0)) ** 2 + 0.3

    class LogLinear(Problem):
        def amplitudes(self, theta, adjoint="forward"):
            g = self.model(theta)
            s = g.stages[0]
            k_rel = s.stiffness_density / gb.stages[0].stiffness_density
            return jnp.exp(ka * jnp.log(s.damping_ratio / 0.065) + kb * jnp.log(k_rel / 1.06)), jnp.asarray(False)

    t = dataclasses.replace(t0, amplitude=np.exp(np.random.default_rng(2).normal(0.0, 0.02, len(t0))))
    return LogLinear(gb, t, names, priors=priors)


@pytest.mark.parametrize("method", ["lm", "adam", "lbfgs"])
def test_held_stage_is_the_fit_of_the_free_parameters(thesis, method):
    """`fit(hold_first=...)` (the mesh damping ratios) first fits the others with damping held at its start
    value: that stage equals the fit of a problem of the others alone (same iterates and
    losses; the held parameter's prior is a constant there and is left out), and damping is
    unchanged by it. It runs on the full problem's compiled functions."""
    gb, _ = thesis
    priors = {D: (0.06, 0.01), K1: (K0[0], 0.2 * K0[0])}
    full = _log_linear_problem(gb, f"{D},{K1}", priors)
    alone = _log_linear_problem(gb, K1, {K1: priors[K1]})
    kw = {"method": method, "max_iter": 6, "learning_rate": 0.05, "progress": False}
    r_full = fit(full, **kw)
    r_alone = fit(alone, **kw)
    n = r_alone.iterations
    assert n >= 2 and r_full.iterations > n
    np.testing.assert_allclose(r_full.history[:n], r_alone.history, rtol=1e-9)
    assert r_full.history[-1] <= r_full.history[n - 1]  # the joint stage goes on from the held one
    # a start of the joint stage is the held stage's end: damping moves only there
    th = full.theta0()
    th_held = _fit_one(full, th, [1], method, 6, 1e-6, 0.05, progress_bar(False, 6, ""))[0]
    assert float(th_held[0]) == float(th[0])
    assert float(th_held[1]) == pytest.approx(float(alone.theta_of(r_alone.values)[0]), rel=1e-9)


@pytest.mark.slow
def test_runout_recovered_from_sidebands(thesis):
    """Targets simulated with a runout of pinion 2 (5 um at 40 deg) on a gearbox whose
    pinion 2 has a known grade-6 pitch-deviation pattern: 1x-3x harmonics and +-1, +-2
    sidebands of both stages at two speeds, read from 0.2 s, noise-free. The pitch pattern
    is what makes the phase visible: alone, a runout's sideband amplitudes do not depend on
    its phase (the phase only turns the sidebands, test_errors). From half the amplitude and
    phase 0 the fit returns the truth; at 3 % noise the standard errors are 0.67 um and
    11 deg (10 of the 60 targets are upper bounds). From the default 0.1 s window, 16
    sidebands are under the leakage of their harmonic and the errors are 2.2 um and 34 deg;
    point samples at 50 kHz gave 0.89 um and 10 deg there, but the two lines that carried
    most of it (stage-2 1x +-2 sidebands) had it from mesh harmonics the sampling folded
    onto them: with the default sinc2 sensor their sensitivity to the runout is 1 % of
    that."""
    from gearjax.model.errors import GearErrors, draw_gear_errors, with_gear_errors

    gb, _ = thesis
    pattern = draw_gear_errors(gb.stages[1], "pinion", 6, 0, 1).pitch
    gb = with_gear_errors(gb, 2, "pinion", GearErrors(0.0, 0.0, pitch=pattern))
    R, P = "runout_pinion_um_2", "runout_phase_pinion_deg_2"
    truth = {R: 5.0, P: 40.0}
    t0 = table(sidebands=(-2, -1, 0, 1, 2), speeds=(1485.0, 1200.0))
    settings = gj.Settings(duration=0.2)  # the +-2 sidebands of stage 2 resolved from their harmonic's leakage
    p = Problem(gb, t0, [R, P], settings=settings)
    a = np.asarray(jax.jit(p.amplitudes)(p.theta_of(truth))[0])
    p = Problem(gb, dataclasses.replace(t0, amplitude=a), [R, P], settings=settings)
    res = fit(p, progress=False, max_iter=30, theta0=p.theta_of({R: 2.5, P: 0.0}))
    assert abs(res.values[R] / truth[R] - 1) < 0.10
    assert abs(res.values[P] - truth[P]) < 10.0
    assert res.std_errors[R] < 0.2 * truth[R] and res.std_errors[P] < 20.0
