"""Gradient-based calibration of the model to measured line amplitudes (issue 6, the fit).

Parameters are chosen by name (`PARAMETERS`), each mapped to an unconstrained value so
that bounds and positivity hold by construction. The loss is the weighted sum of squared
dB residuals, `r = (20 log10 A_model - 20 log10 A_measured) / sigma_dB`, optionally with
Gaussian priors. The default optimiser is Levenberg-Marquardt on the exact Jacobian
(`jax.jacfwd` through the simulation: with a handful of parameters forward mode costs a
few forward runs); `method="adam"` or `"lbfgs"` use optax on the same loss.

The result carries the fitted values, standard errors and correlations from the
Gauss-Newton approximation of the Hessian, `(J^T J)^-1`, the per-target residuals in dB,
and a warning when the information matrix is near singular (a parameter the targets do
not determine), instead of a confident number.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .faults import with_wear
from .gearbox import OperatingPoint
from .simulate import frequencies, simulate
from .spectrum import mesh_lines
from .targets import Targets

WEAR_MAX = 0.3  # wear ratio bound (fraction of L_CD) of the reparametrisation


def _set_damping(gb, x):
    return eqx.tree_at(lambda g: (g.stages[0].damping_ratio, g.stages[1].damping_ratio), gb, (x, x))


def _set_k(j):
    def f(gb, x):
        return eqx.tree_at(lambda g: g.stages[j].stiffness_density, gb, gb.stages[j].stiffness_density * x)
    return f


def _set_wear(j):
    def f(gb, x):
        return with_wear(gb, x, j + 1)
    return f


def _set_gain(gb, x):
    return eqx.tree_at(lambda g: g.sensor.gain, gb, gb.sensor.gain * 10.0 ** (x / 20.0))


def _logit_wear(v):
    return math.log(max(v, 1e-6) / (WEAR_MAX - v))


#: name: (description, unit, to_physical(theta), from_physical(value), apply(gearbox, value))
PARAMETERS = {
    "damping": ("mesh damping ratio (both stages)", "-", jnp.exp, math.log, _set_damping),
    "stiffness_1": ("stage-1 stiffness density / start value", "-", jnp.exp, math.log, _set_k(0)),
    "stiffness_2": ("stage-2 stiffness density / start value", "-", jnp.exp, math.log, _set_k(1)),
    "wear_1": ("stage-1 pinion wear ratio delta/L_CD", "-", lambda t: WEAR_MAX * jax.nn.sigmoid(t), _logit_wear,
               _set_wear(0)),
    "wear_2": ("stage-2 pinion wear ratio delta/L_CD", "-", lambda t: WEAR_MAX * jax.nn.sigmoid(t), _logit_wear,
               _set_wear(1)),
    "gain_db": ("sensor gain / transfer-path factor", "dB", lambda t: t, float, _set_gain),
}
GROUPS = {"stiffness": ("stiffness_1", "stiffness_2"), "wear": ("wear_1",)}


def expand(names) -> tuple:
    """Parameter names, with groups expanded (`stiffness` = both stages, `wear` = stage 1)."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    out = []
    for n in names:
        for m in GROUPS.get(n, (n,)):
            if m not in PARAMETERS:
                raise ValueError(f"unknown parameter {n!r}; choose from {sorted(PARAMETERS) + sorted(GROUPS)}")
            if m not in out:
                out.append(m)
    if not out:
        raise ValueError("no parameters to fit")
    return tuple(out)


def start_values(gearbox, names) -> dict:
    """Physical start values from the gearbox (stiffness ratios start at 1, gain at 0 dB)."""
    # a wear ratio of exactly 0 sits where the bounded map has no slope: start at 1 % of L_CD
    vals = {"damping": float(gearbox.stages[0].damping_ratio), "stiffness_1": 1.0, "stiffness_2": 1.0,
            "wear_1": max(float(gearbox.stages[0].wear_depth / gearbox.stages[0].geometry().L_CD), 0.01),
            "wear_2": max(float(gearbox.stages[1].wear_depth / gearbox.stages[1].geometry().L_CD), 0.01), "gain_db": 0.0}
    return {n: vals[n] for n in names}


@dataclasses.dataclass(frozen=True)
class Settings:
    """Simulation per evaluation: `settle` + `duration` seconds at `dt` (defaults: 0.05 s
    + 0.1 s, which reads the 1x-3x harmonics within 0.06 % of a long run except the
    stage-2 3x line, benchmarks/README.md)."""

    settle: float = 0.05
    duration: float = 0.1
    dt: float = 5e-6


class Problem:
    """A calibration problem: `gearbox` (the start and everything held fixed), `targets`,
    parameter `names`, `settings`, optional Gaussian `priors` {name: (mean, sd)} on the
    physical values."""

    def __init__(self, gearbox, targets: Targets, names, settings: Settings = Settings(), priors=None):
        self.gearbox, self.targets, self.names, self.settings = gearbox, targets, expand(names), settings
        self.start = start_values(gearbox, self.names)
        self.priors = dict(priors or {})
        for n in self.priors:
            if n not in self.names:
                raise ValueError(f"prior on {n!r}, which is not fitted ({self.names})")
        t = targets
        self.H = int(t.harmonic.max())
        self.K = max(1, int(np.abs(t.sideband).max()))
        self.ops = [OperatingPoint.from_human(*row) for row in t.operating_points]
        self._ops = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *self.ops)
        fs = 1.0 / (4.0 * settings.dt)
        for k in range(len(t)):
            f_mesh, _ = frequencies(gearbox, self.ops[t.op_index[k]].speed)
            f = t.harmonic[k] * float(f_mesh[t.stage[k] - 1])
            if f >= fs / 2:
                raise ValueError(f"target {k + 1}: harmonic {t.harmonic[k]} of stage {t.stage[k]} at {f:.0f} Hz is above "
                                 f"the simulation's Nyquist frequency {fs / 2:.0f} Hz (dt = {settings.dt:g} s); "
                                 "the model does not produce it")

    def physical(self, theta) -> dict:
        return {n: PARAMETERS[n][2](theta[i]) for i, n in enumerate(self.names)}

    def theta0(self):
        return jnp.array([PARAMETERS[n][3](self.start[n]) for n in self.names])

    def model(self, theta):
        gb = self.gearbox
        for n, v in self.physical(theta).items():
            gb = PARAMETERS[n][4](gb, v)
        return gb

    def amplitudes(self, theta, adjoint: str = "forward"):
        """Model amplitudes at every target (N,) and whether any simulation failed.
        `adjoint`: "forward" for `jax.jacfwd`, "reverse" for `jax.grad` (`simulate`)."""
        gb = self.model(theta)
        s = self.settings
        hs, sbs = tuple(range(1, self.H + 1)), tuple(range(1, self.K + 1))

        def one(op):
            r = simulate(gb, op, duration=s.duration, settle=s.settle, dt=s.dt, adjoint=adjoint, throw=False)
            ml = mesh_lines(r, harmonics=hs, sidebands=sbs)
            return ml.harmonics, ml.sidebands, r.status

        H, S, status = jax.vmap(one)(self._ops)
        t = self.targets
        st, h = jnp.asarray(t.stage - 1), jnp.asarray(t.harmonic - 1)
        sb = np.asarray(t.sideband)
        side = S[t.op_index, st, h, np.maximum(np.abs(sb) - 1, 0), (sb > 0).astype(int)]
        return jnp.where(jnp.asarray(sb) == 0, H[t.op_index, st, h], side), jnp.any(status != 0)

    def residuals(self, theta, adjoint: str = "forward"):
        """Weighted dB residuals (N,), then one per prior. A simulation that fails (a trial
        step into an unstable region) gives residuals of 1e3, so the optimiser backs off."""
        a, failed = self.amplitudes(theta, adjoint)
        a = jnp.where(failed, 1.0, a)
        r = (20 * jnp.log10(a) - 20 * jnp.log10(jnp.asarray(self.targets.amplitude))) / jnp.asarray(
            self.targets.uncertainty_db)
        r = jnp.where(failed, 1e3, r)
        if self.priors:
            p = self.physical(theta)
            r = jnp.concatenate([r, jnp.stack([(p[n] - m) / sd for n, (m, sd) in self.priors.items()])])
        return r

    def loss(self, theta, adjoint: str = "reverse"):
        r = self.residuals(theta, adjoint)
        return 0.5 * jnp.sum(r**2)


@dataclasses.dataclass
class Result:
    """`values` and `std_errors` (physical, by name), `correlation` (n x n), `residuals_db`
    (per target, model - measured), `loss`, `iterations`, `history` (loss per iteration),
    `identifiable` (False when the information matrix is near singular) and `message`."""

    names: tuple
    values: dict
    std_errors: dict
    correlation: np.ndarray
    residuals_db: np.ndarray
    loss: float
    iterations: int
    history: list
    identifiable: bool
    message: str


def _uncertainty(problem, theta, J):
    JtJ = np.asarray(J.T @ J)
    w, V = np.linalg.eigh(JtJ)
    cond = w.max() / max(w.min(), 1e-300)
    identifiable = bool(w.min() > 1e-10 * max(w.max(), 1e-300) and cond < 1e10)
    cov_t = V @ np.diag(1.0 / np.maximum(w, 1e-300)) @ V.T
    # delta method to physical values
    d = np.asarray(jax.jacfwd(lambda t: jnp.stack(list(problem.physical(t).values())))(theta))
    cov = d @ cov_t @ d.T
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(np.maximum(se, 1e-300), np.maximum(se, 1e-300))
    return se, corr, identifiable, cond


def fit(problem: Problem, method: str = "lm", max_iter: int = 30, tol: float = 1e-6, theta0=None,
        learning_rate: float = 0.05, progress: bool = True) -> Result:
    """Fit `problem`. `method`: "lm" (Levenberg-Marquardt on `jax.jacfwd`), "adam" or
    "lbfgs" (optax, on `jax.value_and_grad`). Stops when the relative loss change falls
    below `tol` or after `max_iter` iterations."""
    if method not in ("lm", "adam", "lbfgs"):
        raise ValueError(f"method = {method!r} is not known: 'lm', 'adam' or 'lbfgs'")
    theta = problem.theta0() if theta0 is None else jnp.asarray(theta0, dtype=float)
    res_fn = jax.jit(problem.residuals)
    jac_fn = jax.jit(jax.jacfwd(problem.residuals))
    bar = _bar(progress, max_iter)
    history = []
    if method == "lm":
        lam = 1e-2
        r = res_fn(theta)
        cost = float(0.5 * jnp.sum(r**2))
        it = 0
        for it in range(1, max_iter + 1):
            J = jac_fn(theta)
            g = J.T @ r
            A = J.T @ J
            improved = False
            for _ in range(8):
                step = jnp.linalg.solve(A + lam * jnp.diag(jnp.diag(A) + 1e-12), -g)
                r_new = res_fn(theta + step)
                c_new = float(0.5 * jnp.sum(r_new**2))
                if math.isfinite(c_new) and c_new < cost:
                    theta, r, lam, improved = theta + step, r_new, max(lam / 3, 1e-7), True
                    break
                lam *= 4
            rel = (cost - c_new) / max(cost, 1e-300) if improved else 0.0
            cost = min(cost, c_new) if improved else cost
            history.append(cost)
            bar(it, cost)
            if not improved or rel < tol:
                break
        iterations = it
    else:
        import optax

        opt = optax.adam(optax.exponential_decay(learning_rate, 50, 0.5)) if method == "adam" else optax.lbfgs()
        vg = jax.jit(jax.value_and_grad(problem.loss))
        state = opt.init(theta)
        prev = None
        iterations = 0
        for it in range(1, max_iter + 1):
            value, grad = vg(theta)
            if method == "lbfgs":
                updates, state = opt.update(grad, state, theta, value=value, grad=grad, value_fn=problem.loss)
            else:
                updates, state = opt.update(grad, state, theta)
            theta = optax.apply_updates(theta, updates)
            history.append(float(value))
            bar(it, float(value))
            iterations = it
            if prev is not None and abs(prev - float(value)) < tol * max(abs(prev), 1e-300):
                break
            prev = float(value)
        r = res_fn(theta)
        cost = float(0.5 * jnp.sum(r**2))
    J = jac_fn(theta)
    se, corr, identifiable, cond = _uncertainty(problem, theta, J)
    values = {n: float(v) for n, v in problem.physical(theta).items()}
    n_t = len(problem.targets)
    resid_db = np.asarray(r[:n_t]) * problem.targets.uncertainty_db
    msg = f"{iterations} iterations, loss {cost:.4g}, condition number of J^T J {cond:.3g}"
    if not identifiable:
        msg += ("; WARNING: the information matrix is near singular: some parameters are not determined by these "
                "targets (see the correlation matrix); their standard errors are not meaningful")
        warnings.warn(msg, stacklevel=2)
    return Result(problem.names, values, dict(zip(problem.names, se.tolist())), corr, resid_db, cost, iterations,
                  history, identifiable, msg)


def _bar(progress, total):
    if not progress:
        return lambda it, loss: None
    try:
        from tqdm import tqdm
    except ImportError:
        return lambda it, loss: None
    pb = tqdm(total=total, desc="calibrate", leave=False)

    def update(it, loss):
        pb.update(1)
        pb.set_postfix(loss=f"{loss:.4g}")
        if it >= total:
            pb.close()
    return update
