"""Gradient-based calibration of the model to measured line amplitudes.

Parameters are chosen by their registry names (`gearjax.parameters.fittable()`), each
mapped by its registry transform to an unconstrained value, so that bounds and
positivity hold by construction; `Problem.filter_spec` gives the leaves they set, for
`eqx.partition`. The loss is the weighted sum of squared
dB residuals, `r = (20 log10 A_model - 20 log10 A_measured) / sigma_dB`, optionally with
Gaussian priors. The default optimiser is Levenberg-Marquardt on the exact Jacobian
(`jax.jacfwd` through the simulation: with a handful of parameters forward mode costs a
few forward runs); `method="adam"` or `"lbfgs"` use optax on the same loss.

Lines that are not detected. A target below `detect_ratio` (default 2, 6 dB) times its
floor is not a measurement of the line but an upper bound on it, and enters the loss one
sided: `r = max(0, 20 log10 A_model - 20 log10 A_bound) / sigma_dB`, `A_bound =
detect_ratio * floor`; a target marked `upper_bound` is one too, bounded by the larger of its
amplitude and `detect_ratio * floor`. The floor is the target's `floor` (e.g. a report's `noise_floor`)
and, for a sideband `i f_m +- k f_r` whose harmonic `i f_m` is also a target, the Hann
leakage envelope of that measured harmonic at the model's analysis window
(`spectrum.hann_sidelobe(k f_r * duration)`): the model's line estimator cannot resolve a
weaker sideband. This matters: the +-f_r sidebands of a healthy or uniformly worn
gearbox with exact gears (no manufacturing errors) are exactly such leakage (measured at 1485 rpm and the default 0.1 s
window: 0.99-1.04 times the envelope for stage 1 and 0.17 times it for stage 2;
at 1200 rpm the stage-1 sidebands sit near a Hann null at 2.0 bins), and fitting
them as values puts the optimiser into a wrong minimum (point-sampled: loss 1954 against 10.8 at the truth
in the synthetic case of tests/test_calibrate.py).

The result carries the fitted values, standard errors and correlations from the
Gauss-Newton approximation of the Hessian, `(J^T J)^-1`, the per-target residuals in dB,
and a warning when the information matrix is near singular (a parameter the targets do
not determine), instead of a confident number.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .. import parameters
from .._progress import progress_bar
from ..files.targets import Targets
from ..model.gearbox import OperatingPoint
from ..model.simulate import Settings, frequencies, simulate
from ..signal.spectrum import hann_sidelobe, mesh_lines


def fitted_parameters(names) -> tuple:
    """Validated names of the parameters to fit (a sequence, or a comma-separated string)."""
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    out = []
    for n in names:
        p = parameters.get(n)
        if not p.fittable:
            raise ValueError(f"{n} cannot be fitted ({p.description}): calibration targets fix the operating point, "
                             "and shape-setting values are fixed when the gearbox is built; `gearjax parameters` marks "
                             "the fittable ones")
        if n not in out:
            out.append(n)
    if not out:
        raise ValueError("no parameters to fit")
    return tuple(out)


def start_values(gearbox, op, names) -> dict:
    """Start values (human units) from the gearbox, raised to each parameter's
    `start_floor` (a bounded map has no slope at its bound, e.g. a wear ratio of 0)."""
    out = {}
    for n in names:
        p = parameters.get(n)
        out[n] = max(float(p.value(gearbox, op)), p.start_floor)
    return out


class Problem:
    """A calibration problem: `gearbox` (the start and everything held fixed), `targets`,
    parameter `names`, `settings`, optional Gaussian `priors` {name: (mean, sd)} on the
    physical values, `detect_ratio` (> 1) the factor over a target's floor below which it
    is an upper bound (module docstring). `upper` (N,) marks those targets, `bound` (N,)
    their bound."""

    def __init__(self, gearbox, targets: Targets, names, settings: Settings = Settings(), priors=None,
                 detect_ratio: float = 2.0):
        if not (isinstance(detect_ratio, (int, float)) and math.isfinite(detect_ratio) and detect_ratio >= 1):
            raise ValueError(f"detect_ratio = {detect_ratio!r}: must be a number >= 1")
        self.gearbox, self.targets, self.names, self.settings = gearbox, targets, fitted_parameters(names), settings
        self._params = parameters.fit_entries(self.names, gearbox)
        self.priors = dict(priors or {})
        for n in self.priors:
            if n not in self.names:
                raise ValueError(f"prior on {n!r}, which is not fitted ({self.names})")
        t = targets
        self.H = int(t.harmonic.max())
        self.K = max(1, int(np.abs(t.sideband).max()))
        self.ops = [OperatingPoint.from_human(*row) for row in t.operating_points]
        self._ops = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *self.ops)
        self.start = start_values(gearbox, self.ops[0], self.names)
        fs = settings.sample_rate
        for k in range(len(t)):
            f_mesh, f_shaft = frequencies(gearbox, self.ops[t.op_index[k]].speed)
            f = t.harmonic[k] * float(f_mesh[t.stage[k] - 1])
            if f >= fs / 2:
                raise ValueError(f"target {k + 1}: harmonic {t.harmonic[k]} of stage {t.stage[k]} at {f:.0f} Hz is above "
                                 f"the simulation's Nyquist frequency {fs / 2:.0f} Hz (dt = {settings.dt:g} s); "
                                 "the model does not produce it")
            f_sb = f + t.sideband[k] * float(f_shaft[t.stage[k] - 1])  # the pinion shaft's, as `mesh_lines` reads
            if t.sideband[k] != 0 and not 0 < f_sb < fs / 2:
                raise ValueError(f"target {k + 1}: sideband {t.sideband[k]:+d} of harmonic {t.harmonic[k]} of stage "
                                 f"{t.stage[k]} falls at {f_sb:.0f} Hz, outside the simulated band (0, {fs / 2:.0f}) Hz; "
                                 "a sideband order is a small integer (+-1, +-2, ...)")
        self.detect_ratio = float(detect_ratio)
        self.floor = self._floors()
        with np.errstate(invalid="ignore"):
            below = np.asarray(t.amplitude < self.detect_ratio * self.floor)
        explicit = np.asarray(t.upper_bound, bool)
        self.upper = below | explicit
        # a bound from the floor where one is known, else the target's own amplitude
        fl = np.where(np.isfinite(self.floor), self.detect_ratio * np.nan_to_num(self.floor, nan=0.0), 0.0)
        self.bound = np.where(self.upper, np.maximum(fl, np.where(explicit, t.amplitude, 0.0)), np.nan)

    def _floors(self):
        """Per target: the larger of its given floor and, for a sideband, the Hann leakage
        envelope of its measured harmonic at the model's window (NaN: no floor known)."""
        t = self.targets
        floor = np.array(t.floor, dtype=float)
        key = {(int(o), int(s), int(h)): a for o, s, h, a, sb in zip(t.op_index, t.stage, t.harmonic, t.amplitude,
                                                                     t.sideband) if sb == 0}
        for k in range(len(t)):
            if t.sideband[k] == 0 or (t.op_index[k], t.stage[k], t.harmonic[k]) not in key:
                continue
            _, f_shaft = frequencies(self.gearbox, self.ops[t.op_index[k]].speed)
            d = abs(int(t.sideband[k])) * float(f_shaft[t.stage[k] - 1]) * self.settings.duration
            leak = key[(t.op_index[k], t.stage[k], t.harmonic[k])] * float(hann_sidelobe(d))
            floor[k] = leak if not np.isfinite(floor[k]) else max(floor[k], leak)
        return floor

    def physical(self, theta) -> dict:
        """Human values {name: value} of the unconstrained coordinates `theta`."""
        return {p.name: p.to_value(theta[i]) for i, p in enumerate(self._params)}

    def theta0(self):
        return jnp.array([p.to_theta(self.start[p.name]) for p in self._params])

    def theta_of(self, values: dict):
        """Unconstrained coordinates of physical `values` {name: value} (e.g. `Result.values`)."""
        return jnp.array([p.to_theta(values[p.name]) for p in self._params])

    def filter_spec(self):
        """Boolean pytree over `(gearbox, operating point)`, True at the leaves the fitted
        parameters set (`gearjax.parameters.filter_spec`), for `eqx.partition`."""
        return parameters.filter_spec(self.gearbox, self.ops[0], self.names)

    def fitted_gearbox(self, result):
        """The gearbox with `result`'s fitted values applied."""
        return self.model(self.theta_of(result.values))

    def model(self, theta):
        """The gearbox at the unconstrained coordinates `theta` (traceable)."""
        gb, op = self.gearbox, self.ops[0]
        for p, v in zip(self._params, self.physical(theta).values()):
            gb, op = p.apply(gb, op, v)
        return gb

    def amplitudes(self, theta, adjoint: str = "forward"):
        """Model amplitudes at every target (N,) and whether any simulation failed.
        `adjoint`: "forward" for `jax.jacfwd`, "reverse" for `jax.grad` (`simulate`)."""
        gb = self.model(theta)
        s = self.settings
        hs, sbs = tuple(range(1, self.H + 1)), tuple(range(1, self.K + 1))

        def one(op):
            # vmapped over the operating points; the fused form, the faster one to run and to
            # compile under a vmapped jacfwd (benchmarks/README.md)
            r = simulate(gb, op, duration=s.duration, settle=s.settle, dt=s.dt, fs=s.fs, adjoint=adjoint,
                         throw=False, form="fused", sensor_filter=s.sensor_filter)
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
        return self.residuals_and_amplitudes(theta, adjoint)[0]

    def residuals_and_amplitudes(self, theta, adjoint: str = "forward"):
        """`(residuals, model amplitudes (N,))` from one set of simulations."""
        a, failed = self.amplitudes(theta, adjoint)
        a_model = a
        a = jnp.where(failed, 1.0, a)
        ref = np.where(self.upper, self.bound, self.targets.amplitude)
        r = (20 * jnp.log10(a) - 20 * jnp.log10(jnp.asarray(ref))) / jnp.asarray(self.targets.uncertainty_db)
        r = jnp.where(jnp.asarray(self.upper), jnp.maximum(r, 0.0), r)
        r = jnp.where(failed, 1e3, r)
        if self.priors:
            p = self.physical(theta)
            r = jnp.concatenate([r, jnp.stack([(p[n] - m) / sd for n, (m, sd) in self.priors.items()])])
        return r, jnp.where(failed, jnp.nan, a_model)

    def loss(self, theta, adjoint: str = "reverse"):
        r = self.residuals(theta, adjoint)
        return 0.5 * jnp.sum(r**2)

    @property
    def compiled(self) -> "_Compiled":
        """The jit-compiled residuals, Jacobian and optax steps of this problem
        (`_Compiled`), built on first use and then shared by every `fit` (each start and
        each stage) and `information` call on it, so a problem is compiled once. The
        compiled functions hold the problem's values as traced on first use: make a new
        `Problem` rather than changing the attributes of one that has been fitted."""
        if getattr(self, "_compiled", None) is None:
            self._compiled = _Compiled(self)
        return self._compiled


class _Compiled:
    """The jitted functions of a `Problem`: `res_amp(theta)` (residuals, amplitudes),
    `res(theta)`, `jac(theta)` (`jax.jacfwd` of the residuals) and, per optax method,
    one optimiser step (`optax_step`)."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.res_amp = jax.jit(problem.residuals_and_amplitudes)
        self.jac = jax.jit(jax.jacfwd(problem.residuals))
        self._steps = {}

    def res(self, theta):
        return self.res_amp(theta)[0]

    def optax_step(self, method: str, learning_rate: float):
        """`(init, step)` for "adam" or "lbfgs": `init(theta)` the optimiser state,
        `step(theta, state, free, base)` ->
        `(theta, state, loss at theta)`, one optax update of the loss (reverse mode) as one
        compiled function (the L-BFGS line search inside it), over the coordinates where the
        boolean mask `free` is set; the others stay at `base`."""
        key = (method, float(learning_rate))
        if key not in self._steps:
            import optax

            opt = optax.adam(optax.exponential_decay(learning_rate, 50, 0.5)) if method == "adam" else optax.lbfgs()

            @jax.jit
            def step(theta, state, free, base):
                def loss(th):  # the held coordinates are constants (zero gradient)
                    return self.problem.loss(jnp.where(free, th, base))

                value, grad = jax.value_and_grad(loss)(theta)
                if method == "lbfgs":
                    updates, state = opt.update(grad, state, theta, value=value, grad=grad, value_fn=loss)
                else:
                    updates, state = opt.update(grad, state, theta)
                return jnp.where(free, optax.apply_updates(theta, updates), base), state, value

            def init(theta):  # strongly typed: optax.lbfgs's weak-typed scalars would make step compile twice
                return jax.tree.map(lambda x: jnp.array(x, dtype=jnp.result_type(x)), opt.init(theta))

            self._steps[key] = (init, step)
        return self._steps[key]


@dataclasses.dataclass
class Result:
    """`values` and `std_errors` (physical, by name), `correlation` (n x n), `residuals_db`
    (per target, model - measured), `loss`, `iterations`, `history` (loss per iteration),
    `identifiable` (False when the information matrix is near singular), `message`,
    `upper` (per target: True where the target is an upper bound, not a detection) and
    `starts` (final loss of each start of a multi-start fit), `determined` (by name,
    `Information`) and `amplitudes` (the fitted model's amplitude at every target)."""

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
    upper: np.ndarray = None
    starts: list = dataclasses.field(default_factory=list)
    determined: dict = dataclasses.field(default_factory=dict)
    amplitudes: np.ndarray = None


@dataclasses.dataclass
class Information:
    """Gauss-Newton uncertainty at a point: `std_errors` (physical, by name), `correlation`,
    `determined` (by name: the unconstrained standard error is under the parameter's
    `determined_se`, 0.5 by default: a factor e^0.5 = 1.65 for the log-mapped ones),
    `condition` (of J^T J) and `identifiable` (well conditioned and all determined)."""

    std_errors: dict
    correlation: np.ndarray
    determined: dict
    condition: float
    identifiable: bool

    def undetermined(self) -> list:
        return [n for n, ok in self.determined.items() if not ok]


def covariance(J, names=()) -> tuple:
    """`(condition, cov)`: the condition number of `J^T J` and the Gauss-Newton covariance
    `(J^T J)^-1` of the coordinates, `J` (N, n) the Jacobian of the weighted residuals.
    Taken from the singular value decomposition of `J` with its columns scaled to unit norm,
    without forming `J^T J`, whose condition number is the square of `J`'s (for columns
    1e-7 apart in angle the eigenvalues of `J^T J` gave variances 6 % off, the SVD 2.7e-10;
    tests/test_calibrate.py); a direction the data do not see gets a variance of 1e300, and
    makes the condition number 1e300 (its cap). A `J` with a non-finite entry
    is an error that names its columns (`names`, the coordinates in order; indices past
    them are named by number)."""
    J = np.asarray(J, dtype=float)
    bad = np.flatnonzero(~np.all(np.isfinite(J), axis=0))
    if bad.size:
        cols = [names[i] if i < len(names) else f"coordinate {i}" for i in bad]
        raise RuntimeError(f"the Jacobian of the fit is not finite in the column(s) of {', '.join(cols)}: a simulation "
                           "tangent overflowed at these values; start the fit nearer to plausible values or hold those "
                           "parameters")
    s = np.linalg.svd(J, compute_uv=False)
    ratio = s.max() / s.min() if s.size and s.min() > 0 else math.inf
    cond = float(ratio**2) if ratio < 1e150 else 1e300 if s.size else 1.0
    m = np.max(np.abs(J), axis=0) if J.size else np.ones(J.shape[1])
    m = np.where(m > 0, m, 1.0)
    d = m * np.linalg.norm(J / m, axis=0)  # scaled first: no overflow for entries over 1e154
    d = np.where(d > 0, d, 1.0)
    _, sv, Vt = np.linalg.svd(J / d, full_matrices=False)
    with np.errstate(over="ignore"):
        cov = (Vt.T / np.maximum(sv**2, 1e-300)) @ Vt / d[:, None] / d[None, :]
    return cond, np.clip(cov, -1e300, 1e300)  # beyond 1e300: a direction nothing sees


def information(problem: Problem, theta=None, J=None) -> Information:
    """Standard errors and correlations from `(J^T J)^-1` at `theta` (default: the start),
    `J` the Jacobian of the weighted residuals (computed when not given). Use it before
    measuring to see which parameters a set of targets can determine (experimental design)."""
    theta = problem.theta0() if theta is None else jnp.asarray(theta, dtype=float)
    if J is None:
        J = problem.compiled.jac(theta)
    cond, cov_t = covariance(J, problem.names)
    well = bool(cond < 1e10)
    se_t = np.sqrt(np.maximum(np.diag(cov_t), 0.0))
    determined = {n: bool(well and se_t[i] < parameters.get(n).determined_se) for i, n in enumerate(problem.names)}
    # delta method to physical values
    d = np.asarray(jax.jacfwd(lambda t: jnp.stack(list(problem.physical(t).values())))(theta))
    cov = d @ cov_t @ d.T
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    corr = cov / np.outer(np.maximum(se, 1e-300), np.maximum(se, 1e-300))
    return Information(dict(zip(problem.names, se.tolist())), corr, determined, cond,
                       well and all(determined.values()))


def fit(problem: Problem, method: str = "lm", max_iter: int = 30, tol: float = 1e-6, theta0=None,
        learning_rate: float = 0.05, progress: bool = True, starts: int = 1, spread: float = 0.5,
        seed: int = 0, hold_first=("mesh_damping_ratio", "mesh_damping_ratio_1", "mesh_damping_ratio_2")) -> Result:
    """Fit `problem`. `method`: "lm" (Levenberg-Marquardt on `jax.jacfwd`), "adam" (with an
    exponentially decaying learning rate from `learning_rate`, halved every 50 steps) or
    "lbfgs" (optax, on `jax.value_and_grad`). Stops when the relative loss change falls
    below `tol` or after `max_iter` iterations.

    `starts` > 1 runs a multi-start: the first from `theta0` (default: the gearbox's
    values), the others from points drawn (seed `seed`) around it with a standard deviation
    of `spread` in the unconstrained coordinates (a factor of about e^0.5 = 1.65 for the
    log-mapped parameters); the result is the lowest loss, `Result.starts` lists all. The
    compiled residual and Jacobian are shared by the starts.

    `hold_first` (default: the mesh damping ratios): when these are fitted together with others, each
    start first fits the others with these held at their start values, then all of them
    from there. Why damping: the mesh damping shows in the line amplitudes only through a
    resonance (away from one, below 0.10 dB per e-fold of the damping ratio at 1200-1560
    rpm for the thesis gearbox, measured with `jax.jacfwd`), and a line on a resonance makes
    the loss multimodal in damping and stiffness together. Measured on the synthetic case
    of tests/test_calibrate.py (1485 and 3590 rpm, 3x f_m1, 10.4 kHz, near the 10.5 kHz
    stage-1 mesh mode): held first, the fit reaches loss 0.674 (the truth gives 1.886) in 9
    iterations; all four at once reach the same minimum in 4. With the gearbox file's
    first-guess low-frequency values (a 15.4 Hz first mode instead of 84.7 Hz; measured with
    point samples, `sensor_filter="none"`) all four at once stopped at loss 536 (damping
    0.015, the wear stuck at 1.1 %; four starts: 529-545) where the held fit reached the
    truth: whether the joint fit is trapped depends on the gearbox, and holding damping
    first costs a few iterations. Pass `hold_first=()` for a single stage."""
    if method not in ("lm", "adam", "lbfgs"):
        raise ValueError(f"method = {method!r} is not known: 'lm', 'adam' or 'lbfgs'")
    if not (isinstance(starts, int) and starts >= 1):
        raise ValueError(f"starts = {starts!r}: must be an integer >= 1")
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ValueError(f"max_iter = {max_iter!r}: must be an integer >= 1")
    base = problem.theta0() if theta0 is None else jnp.asarray(theta0, dtype=float)
    if base.shape != (len(problem.names),):
        raise ValueError(f"theta0 has shape {base.shape}; expected ({len(problem.names)},) for {problem.names}")
    fns = problem.compiled
    rng = np.random.default_rng(seed)
    runs = []
    every = list(range(len(problem.names)))
    free = [i for i, n in enumerate(problem.names) if n not in tuple(hold_first)]
    held = [n for n in problem.names if n in tuple(hold_first)]
    for k in range(starts):
        th0 = base if k == 0 else base + spread * jnp.asarray(rng.normal(size=base.shape))
        tag = f" {k + 1}/{starts}" if starts > 1 else ""
        pre_hist, pre_it = [], 0
        if held and free:
            bar = progress_bar(progress, max_iter, f"calibrate{tag}, {'+'.join(held)} held")
            th0, _, _, pre_hist, pre_it = _fit_one(problem, th0, free, method, max_iter, tol, learning_rate, bar)
        bar = progress_bar(progress, max_iter, f"calibrate{tag}")
        th, r, cost, hist, it = _fit_one(problem, th0, every, method, max_iter, tol, learning_rate, bar)
        runs.append((th, r, cost, pre_hist + hist, pre_it + it))
    best = min(range(starts), key=lambda k: runs[k][2] if math.isfinite(runs[k][2]) else math.inf)
    theta, r, cost, history, iterations = runs[best]
    info = information(problem, theta, fns.jac(theta))
    amplitudes = np.asarray(fns.res_amp(theta)[1])
    values = {n: float(v) for n, v in problem.physical(theta).items()}
    n_t = len(problem.targets)
    resid_db = np.asarray(r[:n_t]) * problem.targets.uncertainty_db
    msg = f"{iterations} iterations, loss {cost:.4g}, condition number of J^T J {info.condition:.3g}"
    if starts > 1:
        msg += f"; best of {starts} starts (start {best + 1}; losses " + ", ".join(f"{x[2]:.4g}" for x in runs) + ")"
    if not info.identifiable:
        bad = info.undetermined()
        msg += (f"; WARNING: {', '.join(bad) if bad else 'some parameters'} not determined by these targets "
                "(standard error over a factor 1.65, or a near-singular information matrix; see the correlation "
                "matrix): do not trust the fitted value")
        warnings.warn(msg, stacklevel=2)
    return Result(problem.names, values, info.std_errors, info.correlation, resid_db, cost, iterations,
                  history, info.identifiable, msg, problem.upper.copy(), [float(x[2]) for x in runs], info.determined,
                  amplitudes)


def _fit_one(problem, theta, free, method, max_iter, tol, learning_rate, bar):
    """One optimisation of the coordinates `free` (indices) from `theta`, the others held:
    `(theta, residuals, loss, history, iterations)`. The residuals and the loss leave out
    the prior rows of held parameters (constants here), so a held stage is the fit of the
    free parameters alone; the compiled functions are the full problem's."""
    fns = problem.compiled
    n_t = len(problem.targets)
    held_priors = [k for k, n in enumerate(problem.priors) if problem.names.index(n) not in free]
    rows = np.array([k for k in range(n_t + len(problem.priors)) if k - n_t not in held_priors])
    cols = jnp.array(free)
    history = []
    if method == "lm":
        lam = 1e-2
        r = fns.res(theta)[rows]
        cost = float(0.5 * jnp.sum(r**2))
        it = 0
        for it in range(1, max_iter + 1):
            J = fns.jac(theta)[rows][:, cols]
            g = J.T @ r
            A = J.T @ J
            improved = False
            for _ in range(8):
                step = jnp.linalg.solve(A + lam * jnp.diag(jnp.diag(A) + 1e-12), -g)
                th_new = theta.at[cols].add(step)
                r_new = fns.res(th_new)[rows]
                c_new = float(0.5 * jnp.sum(r_new**2))
                if math.isfinite(c_new) and c_new < cost:
                    theta, r, lam, improved = th_new, r_new, max(lam / 3, 1e-7), True
                    break
                lam *= 4
            rel = (cost - c_new) / max(cost, 1e-300) if improved else 0.0
            cost = min(cost, c_new) if improved else cost
            history.append(cost)
            bar.update(1)
            bar.set_postfix(loss=f"{cost:.4g}")
            if not improved or rel < tol:
                break
        bar.close()
        return theta, r, cost, history, it
    init, step = fns.optax_step(method, learning_rate)
    mask = jnp.zeros(theta.shape, bool).at[cols].set(True)
    p = problem.physical(theta)  # the held priors' constant part of the loss
    const = sum(0.5 * float((p[n] - m) / sd) ** 2 for k, (n, (m, sd)) in enumerate(problem.priors.items())
                if k in held_priors)
    base = theta
    state = init(theta)
    prev = None
    iterations = 0
    for it in range(1, max_iter + 1):
        theta, state, value = step(theta, state, mask, base)
        value = float(value) - const
        history.append(value)
        bar.update(1)
        bar.set_postfix(loss=f"{value:.4g}")
        iterations = it
        if prev is not None and abs(prev - value) < tol * max(abs(prev), 1e-300):
            break
        prev = value
    bar.close()
    r = fns.res(theta)[rows]
    return theta, r, float(0.5 * jnp.sum(r**2)), history, iterations
