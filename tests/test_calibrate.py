"""Calibration (issue 6, the fit): synthetic recovery, Jacobian vs finite differences, errors."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gearjax.calibrate import PARAMETERS, Problem, expand, fit
from gearjax.targets import targets_from_rows

TRUTH = {"damping": 0.065, "stiffness_1": 1.06, "stiffness_2": 0.95, "wear_1": 0.03}
SIGMA_DB = 20 * np.log10(1.03)  # 3 % multiplicative noise


def table(sidebands=(0,), speeds=(1485.0, 1200.0), harmonics=(1, 2, 3)):
    rows = [{"speed_rpm": sp, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": st, "harmonic": h, "sideband": sb,
             "amplitude": 1.0, "uncertainty_db": SIGMA_DB}
            for sp in speeds for st in (1, 2) for h in harmonics for sb in sidebands]
    return targets_from_rows(rows, "synthetic")


@pytest.fixture(scope="module")
def synthetic(thesis):
    """Targets made by the model at TRUTH, with 3 % multiplicative noise (fixed seed)."""
    gb, _ = thesis
    t0 = table()
    p = Problem(gb, t0, "damping,stiffness,wear")
    th = jnp.array([PARAMETERS[n][3](TRUTH[n]) for n in p.names])
    a = np.asarray(jax.jit(p.amplitudes)(th)[0])
    noise = np.exp(np.random.default_rng(0).normal(0.0, np.log(1.03), a.size))
    return Problem(gb, dataclasses.replace(t0, amplitude=a * noise), "damping,stiffness,wear")


@pytest.mark.slow
def test_synthetic_recovery_from_the_default_start(synthetic, thesis):
    """1x-3x harmonics of both stages at two speeds, 3 % noise, from the default gearbox.
    Measured: damping 0.060 (truth 0.065), stiffness 1.047 / 0.955 (1.06 / 0.95), wear
    2.96 % (3 %), 11 Levenberg-Marquardt iterations, 1.7-2.4 min on the 2-core machine.

    Sidebands are not in these targets: for a healthy or uniformly worn gearbox the model's
    +-f_r lines are window leakage of the harmonics (no tooth-to-tooth variation), and with
    them in the targets the fit stops in a wrong minimum (loss 2114 instead of 2.3)."""
    res = fit(synthetic, progress=False, max_iter=25)
    v, se = res.values, res.std_errors
    assert abs(v["damping"] / TRUTH["damping"] - 1) < 0.10
    assert abs(v["stiffness_1"] / TRUTH["stiffness_1"] - 1) < 0.05
    assert abs(v["stiffness_2"] / TRUTH["stiffness_2"] - 1) < 0.05
    assert abs(v["wear_1"] - TRUTH["wear_1"]) < 0.005  # fraction of L_CD
    for n in TRUTH:  # the reported standard errors cover the truth (2 sigma)
        assert abs(v[n] - TRUTH[n]) <= 2 * se[n], (n, v[n], se[n])
    assert res.identifiable
    assert res.residuals_db.shape == (12,) and np.all(np.abs(res.residuals_db) < 5 * SIGMA_DB)
    assert res.history[-1] < 0.01 * res.history[0]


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
        expand("damping,spring")
    assert expand("stiffness,wear") == ("stiffness_1", "stiffness_2", "wear_1")
    with pytest.raises(ValueError, match="harmonic 20 of stage 1 at .* is above the simulation's Nyquist"):
        Problem(gb, table(harmonics=(20,)), "damping")
    with pytest.raises(ValueError, match="prior on 'wear_1', which is not fitted"):
        Problem(gb, table(), "damping", priors={"wear_1": (0.0, 0.01)})
    with pytest.raises(ValueError, match="method = 'sgd' is not known"):
        fit(Problem(gb, table(), "damping"), method="sgd")


@pytest.mark.slow
@pytest.mark.parametrize("method", ["adam", "lbfgs"])
def test_optax_methods_lower_the_loss(thesis, method):
    """The optax path (reverse-mode gradient) on a one-parameter problem: damping from 0.05
    towards targets made at 0.065, one speed, 1x-3x harmonics of both stages."""
    gb, _ = thesis
    t0 = table(speeds=(1485.0,))
    p = Problem(gb, t0, "damping")
    a = np.asarray(jax.jit(p.amplitudes)(jnp.array([np.log(0.065)]))[0])
    p = Problem(gb, dataclasses.replace(t0, amplitude=a), "damping")
    res = fit(p, method=method, max_iter=2, learning_rate=0.1, progress=False)
    assert len(res.history) >= 2 and all(np.isfinite(res.history))
    assert res.loss < res.history[0]
    assert abs(res.values["damping"] - 0.065) < abs(0.05 - 0.065)
