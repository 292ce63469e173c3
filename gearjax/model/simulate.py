"""Time simulation of the gearbox with diffrax: one jitted entry point, `simulate`."""

from __future__ import annotations

import dataclasses
import enum
import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _validation as V
from .._programs import cached
from .._progress import solver_progress_meter
from .dynamics import FORMS, N_DOF, N_STATE, build_model, initial_state, max_natural_frequency, static_equilibrium
from .gearbox import DOF_NAMES, TRANSLATION_NAMES, Gearbox, OperatingPoint

# the solvers live in `solvers`, which imports diffrax: a process that runs only programs
# from the program cache (a second `gearjax simulate`) or no simulation at all never loads
# diffrax and its dependencies (about 0.3 s of import on the 2-core machine)
SOLVER_NAMES = ("rk4", "tsit5", "dopri5", "dopri8", "kvaerno5")


def __getattr__(name):  # `RK4`, `RK4Unrolled`, `SOLVERS`, from `solvers` on first use
    if name in ("RK4", "RK4Unrolled", "SOLVERS"):
        from . import solvers

        return getattr(solvers, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
class Status(enum.IntEnum):
    """Outcome of a simulation, `Response.status` (an integer array under `jit` and `vmap`).
    `Status(code).message` says what happened and what to change."""

    ok = 0
    diverged = 1
    max_steps = 2
    invalid_input = 3

    @property
    def message(self) -> str:
        return _STATUS_MESSAGES[self]


_STATUS_MESSAGES = {
    Status.ok: "finished",
    Status.diverged: ("diverged (non-finite or unphysically large state, or a fixed step beyond the stability limit "
                      "dt < 2.6/omega_max of RK4 with the highest natural frequency omega_max of the linear model, "
                      "`dynamics.max_natural_frequency`): reduce dt (5e-6 s is safe for the thesis gearbox), or check "
                      "stiffness and mass values"),
    Status.max_steps: ("hit max_steps before its end time: raise max_steps, loosen rtol/atol, or use a fixed step "
                       "(adaptive=False)"),
    Status.invalid_input: ("was given invalid input: a traced parameter is NaN or infinite, or a wear depth is negative "
                           "or removes the whole path of contact (wear_depth + wear_depth_gear >= L_CD); check the "
                           "values swept, vmapped or fitted"),
}


def invalid_input(gearbox, op):
    """True (a traced bool) when a float in `gearbox` or `op` is NaN or infinite, or a wear
    depth is negative or leaves no path of contact: values that reach the model as traced
    arrays (under `jit`, `vmap`, `grad`) and so pass the eager checks."""
    leaves = [jnp.asarray(x) for x in jax.tree_util.tree_leaves((gearbox, op))
              if isinstance(x, (float, np.floating)) or (isinstance(x, (jax.Array, np.ndarray))
                                                          and jnp.issubdtype(x.dtype, jnp.inexact))]
    bad = ~jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))
    for st in gearbox.stages:
        L_CD = st.geometry().L_CD
        bad = bad | (st.wear_depth < 0) | (st.wear_depth_gear < 0) | (st.wear_depth + st.wear_depth_gear >= L_CD)
    return bad


@dataclasses.dataclass(frozen=True)
class Settings:
    """How a sweep point or a calibration evaluation is simulated and read: `settle` +
    `duration` seconds at step `dt`, sampled at `fs` (defaults 0.05 s + 0.1 s at 5 us,
    `fs` None: 1/(4 dt) = 50 kHz), the `sensor_filter` (default "auto", which is "sinc2"
    wherever `settle` >= 5/fs, as at the defaults; `simulate`), the mesh `harmonics` 1..H
    and sideband orders 1..`sidebands` a sweep records (a calibration reads the lines its
    targets name). At the defaults the sinc2 sensor reads the 1x-3x harmonics of the thesis
    gearbox within 7.7e-5 of a converged run; point samples (`sensor_filter="none"`) read
    the stage-2 3x line 13.7 % off, from a folded mesh harmonic (docs/model/numerics.md,
    "Sampling and aliasing")."""

    duration: float = 0.1
    settle: float = 0.05
    dt: float = 5e-6
    harmonics: int = 3
    sidebands: int = 1
    fs: float | None = None
    sensor_filter: str = "auto"

    def __post_init__(self):  # checked when made, before a sweep or a fit starts
        _check_times(self.duration, self.settle, self.dt, "Settings.")
        if self.fs is not None:
            V.positive("Settings.fs", self.fs, "Hz")
        _check_sensor_filter(self.sensor_filter, self.settle, self.sample_rate, "Settings.")
        for name, lo in (("harmonics", 1), ("sidebands", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"Settings.{name} = {v!r} is not allowed: it must be an integer >= {lo}")

    @property
    def sample_rate(self) -> float:
        """The rate the lines are read at (Hz): `fs`, or 1/(4 dt) where it is None."""
        return 1.0 / (4.0 * self.dt) if self.fs is None else float(self.fs)

    @property
    def resolved_sensor_filter(self) -> str:
        """The sensor filter the runs use: `sensor_filter`, with "auto" resolved
        (`resolve_sensor_filter`)."""
        return resolve_sensor_filter(self.sensor_filter, self.settle, self.sample_rate)


class SimulationError(RuntimeError):
    """A simulation failed (diverged or ran out of steps); the message says what to change."""


class Response(eqx.Module):
    """Result of `simulate`: sampled after the settling time.

    `t` (s, absolute time from the start, including the discarded settling time: the
    sample instants `settle + k/fs`, each `SAMPLE_OFFSET` dt later, `_saved_times`),
    `q` (N, 18) DOFs (rotations relative to the nominal rotation, rad; translations, m),
    `v` (N, 18) their rates, `acceleration` (N, 12) accelerations of the translational
    DOFs (m/s^2; with `sensor_filter="sinc2"` their filtered triangular means),
    `shaft_angle` (N, 6) absolute angles of the rotating bodies (rad),
    `sensor` (N,) the sensor signal (m/s^2 times the sensor gain), `fs` sample rate (Hz),
    `mesh_frequency` (2,) and `shaft_frequency` (3,) nominal frequencies (Hz: input,
    intermediate, output shaft), `status` a `Status` code (0 ok, 1 diverged, 2 max_steps),
    `sensor_filter` how the accelerations were sampled ("none" or "sinc2", "auto" resolved).
    """

    t: jnp.ndarray
    q: jnp.ndarray
    v: jnp.ndarray
    acceleration: jnp.ndarray
    shaft_angle: jnp.ndarray
    sensor: jnp.ndarray
    mesh_frequency: jnp.ndarray
    shaft_frequency: jnp.ndarray
    status: jnp.ndarray
    fs: float = eqx.field(static=True)
    sensor_filter: str = eqx.field(static=True, default="none")
    dof_names: tuple = eqx.field(static=True, default=DOF_NAMES)
    translation_names: tuple = eqx.field(static=True, default=TRANSLATION_NAMES)

    def dof(self, name: str):
        """Time series of the DOF `name` (see `dof_names`)."""
        if name not in self.dof_names:
            raise ValueError(f"unknown DOF {name!r}; known: {self.dof_names}")
        return self.q[:, self.dof_names.index(name)]


def frequencies(gearbox: Gearbox, speed):
    """Nominal mesh frequencies (2,) and shaft frequencies (3,) in Hz at input speed (rad/s).

    `f_m1 = z_1 f_r1`, `f_r2 = f_r1 z_1/z_2`, `f_m2 = z_3 f_r2`, `f_r3 = f_r2 z_3/z_4`."""
    s1, s2 = gearbox.stages
    fr1 = speed / (2 * math.pi)
    fr2 = fr1 * s1.z_p / s1.z_g
    fr3 = fr2 * s2.z_p / s2.z_g
    return jnp.stack([s1.z_p * fr1, s2.z_p * fr2]), jnp.stack([fr1, fr2, fr3])


SENSOR_FILTERS = ("auto", "none", "sinc2")
SINC2_TAPS = 9  # taps of the pass-band compensation of `sensor_filter="sinc2"`
SINC2_BAND = 0.2  # its band, a share of fs


@functools.cache
def sinc2_compensation():
    """Taps (`SINC2_TAPS`,) of the symmetric FIR that flattens the sinc^2 response of the
    triangular mean (`simulate(sensor_filter="sinc2")`): the least-squares fit of
    `H(f) sinc^2(f/fs) = 1` on 0 <= f <= `SINC2_BAND` fs (5001 points), `H(f) = c_0 + 2
    sum_m c_m cos(2 pi m f/fs)`. Flat to 4.0e-6 in that band (tests/test_signal.py
    checks 5e-6); NumPy, computed once."""
    m = SINC2_TAPS // 2
    x = np.linspace(0.0, SINC2_BAND, 5001)
    basis = np.stack([np.ones_like(x)] + [2.0 * np.cos(2.0 * np.pi * k * x) for k in range(1, m + 1)], axis=1)
    c = np.linalg.lstsq(basis * (np.sinc(x) ** 2)[:, None], np.ones_like(x), rcond=None)[0]
    return np.concatenate([c[:0:-1], c])


def _filter_margin(sensor_filter: str) -> int:
    """Samples a sensor filter needs beyond each end of the record."""
    return SINC2_TAPS // 2 + 1 if sensor_filter == "sinc2" else 0


def _check_times(duration, settle, dt, prefix=""):
    """The analysed duration, the settling time and the step (s), as `simulate` and
    `Settings` take them; `prefix` names the owner in the message."""
    V.positive(f"{prefix}duration", duration, "s")
    V.in_range(f"{prefix}settle", settle, 0.0, 1e4, "s")
    V.positive(f"{prefix}dt", dt, "s")
    if dt > 1e-3:
        raise ValueError(f"{prefix}dt = {dt} s is far too large for mesh dynamics (modes up to ~20 kHz); use dt <= 1e-5 s "
                         "(default 5e-6 s)")


def _check_options(duration, settle, dt, fs, solver, max_steps, sensor_filter="none"):
    _check_sensor_filter(sensor_filter, settle, fs)
    if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"max_steps = {max_steps!r}: must be a positive integer")
    _check_times(duration, settle, dt)
    V.positive("fs", fs, "Hz")
    if fs * dt > 1.0 + 1e-9:
        raise ValueError(f"fs = {fs} Hz samples faster than the step dt = {dt} s; use fs <= 1/dt = {1 / dt:.6g} Hz")
    if solver not in SOLVER_NAMES:
        raise ValueError(f"solver = {solver!r} is not known; choose one of {sorted(SOLVER_NAMES)}")


def _check_sensor_filter(sensor_filter, settle, fs, prefix=""):
    if sensor_filter not in SENSOR_FILTERS:
        raise ValueError(f"{prefix}sensor_filter = {sensor_filter!r} is not known: 'auto' (default: 'sinc2' where settle "
                         "allows), 'none' (point samples) or 'sinc2' (the triangular mean of the acceleration over "
                         "+-1/fs, flattened; docs/model/numerics.md, \"Sampling and aliasing\")")
    if sensor_filter == "auto":
        return
    need = _filter_margin(sensor_filter) / fs
    if settle < need - 1e-12:
        raise ValueError(f"{prefix}settle = {settle} s is too short for {prefix}sensor_filter = {sensor_filter!r}: it "
                         f"reads {_filter_margin(sensor_filter)} samples before the record, so settle >= {need:.6g} s "
                         f"at fs = {fs:.6g} Hz (or sensor_filter = 'none', point samples)")


def resolve_sensor_filter(sensor_filter: str, settle: float, fs: float) -> str:
    """The sensor filter a run uses: "auto" is "sinc2" where the settling time holds the
    samples it reads before the record (`settle` >= 5/fs, 0.1 ms at 50 kHz) and "none"
    (point samples) where it does not, such as a run read from t = 0; "none" and "sinc2"
    are themselves. **Raises** `ValueError` for an unknown name."""
    _check_sensor_filter(sensor_filter, settle, fs)
    if sensor_filter != "auto":
        return sensor_filter
    return "sinc2" if settle >= _filter_margin("sinc2") / fs - 1e-12 else "none"


def simulate(gearbox: Gearbox, op: OperatingPoint, *, duration: float = 1.0, settle: float = 0.3,
             dt: float = 5e-6, fs: float | None = None, solver: str = "rk4", adaptive: bool = False,
             rtol: float = 1e-6, atol: float = 1e-9, max_steps: int | None = None,
             friction=None, y0_offset=None, throw: bool = True, progress: bool = False, init: str = "loaded",
             adjoint: str = "auto", form: str = "auto", sensor_filter: str = "auto") -> Response:
    """Simulate the gearbox at an operating point and return a `Response`.

    Starts at the steady speed from the static equilibrium under the mean load (mean
    mesh stiffness), integrates `settle + duration` seconds and samples the last
    `duration` seconds at `fs` (Hz, default `1/(4 dt)`, i.e. 50 kHz at dt = 5 us).
    `sensor_filter="sinc2"` samples the accelerations and the sensor signal as the mean of
    the acceleration over +-1/fs about each instant with triangular weights, which is the
    second difference of the displacements times fs^2 (exact, and no vector-field
    evaluation per sample), then flattens its sinc^2 response with a 9-tap FIR
    (`sinc2_compensation`, flat to 4e-6 up to fs/5); what would fold below fs/10 is 38 dB
    down or more (63 dB below fs/40). It needs `settle` >= 5/fs. `sensor_filter="none"`
    takes point samples with no anti-aliasing filter, so mesh harmonics above `fs / 2` fold
    onto the band (the thesis gearbox's stage-2 3x line, read at 50 kHz from 0.05 s + 0.1 s,
    13.7 % off).
    "auto" (default) is "sinc2" where `settle` >= 5/fs and "none" where not (a run read
    from t = 0); `Response.sensor_filter` says which. Alternatively take `fs = 1 / dt` and
    `gj.decimate(response.sensor, 1 / dt, 4)` (100 dB, four times the samples held).
    docs/model/numerics.md, "Sampling and aliasing", has the measurements.
    `init="loaded"` (default) includes the mean friction loads in that equilibrium and
    presets the speed controller's integral (`dynamics.initial_state`), which shortens
    the start-up transient; `init="static"` starts friction-free (v = 0, integral 0).
    `adjoint`: how derivatives go through the solver. "auto" (default): for runs that are
    not differentiated; RK4 steps with its stages written out (`RK4Unrolled`, the faster
    form per step); `jax.grad` still works, through diffrax's checkpointed adjoint, but
    slower than with "reverse". "reverse": for `jax.grad`; the same checkpointed adjoint
    with diffrax's tableau RK4, whose reverse pass is the cheaper one. "forward": diffrax
    `ForwardMode`, for `jax.jacfwd` / `jax.jvp` (the calibration's Jacobian), with
    `RK4Unrolled`. The same numbers to rounding in every case; the timings are in
    benchmarks/README.md.
    `form` of the equations of motion, the same numbers to 1e-11 either way:
    "fused" evaluates both stages' contact points as one array (`generalized_forces`),
    "by_stage" stage by stage (`generalized_forces_by_stage`, the readable reference).
    "auto" (default) is "fused", the faster one now for one trajectory, under `jax.vmap`
    and in forward mode (benchmarks/README.md); `gj.sweep` and the calibration use it too.

    **Arguments:** `gearbox`, `op`; keyword-only: `duration`, `settle` (s); `dt` step
    (s; the initial step when `adaptive`); `solver` one of `rk4` (default), `tsit5`,
    `dopri5`, `dopri8`, `kvaerno5`; `adaptive` uses a PID step-size controller with
    `rtol`, `atol`; `max_steps` (default: enough fixed steps plus 10 %); `friction`
    overrides `gearbox.friction`; `y0_offset` (37,) is added to the initial state
    (q, v, integral of the speed error), e.g. an impulse as an initial velocity; `throw`: raise `SimulationError` on divergence or
    max_steps (under `jit`/`vmap` through `eqx.error_if`), otherwise report it in
    `Response.status` and return zeros for the state, accelerations and sensor signal.

    `progress=True` shows a progress bar (tqdm, extra `[cli]`). With fixed RK4 steps and
    concrete inputs the run is then made in 50 pieces, one compiled call each, with the
    same steps at the same times as one call (the same numbers to rounding,
    tests/test_transforms.py), so the bar needs no host callback and the programs can be
    kept in the persistent compilation cache (`gj.use_compilation_cache`); otherwise
    diffrax's progress meter is used.

    Durations, `dt`, `fs` and `solver` fix array shapes and are static: changing them
    recompiles. Everything in `gearbox` and `op` that is a float can be traced
    (differentiated, vmapped) without recompiling.
    """
    V.positive("dt", dt, "s")  # before the default fs divides by it
    fs = 1.0 / (4.0 * dt) if fs is None else fs
    _check_options(duration, settle, dt, fs, solver, max_steps, sensor_filter)
    sensor_filter = resolve_sensor_filter(sensor_filter, settle, fs)
    if adaptive and solver == "rk4":
        raise ValueError("solver = 'rk4' has no error estimate; for adaptive stepping choose 'tsit5', 'dopri5', 'dopri8' or 'kvaerno5'")
    if V.is_concrete(op.speed, op.load_torque, op.oil_temperature):
        V.positive("op.speed", op.speed, "rad/s")
        V.in_range("op.load_torque", op.load_torque, 0.0, 1e6, "N m")
        V.in_range("op.oil_temperature", op.oil_temperature, 243.15, 423.15, "K")
    if friction is not None:
        gearbox = eqx.tree_at(lambda g: g.friction, gearbox, friction)
    if adjoint not in ("auto", "reverse", "forward"):
        raise ValueError(f"adjoint = {adjoint!r} is not known: 'auto' (runs not differentiated), 'reverse' "
                         "(jax.grad) or 'forward' (jax.jacfwd)")
    if form not in ("auto", *FORMS):
        raise ValueError(f"form = {form!r} is not known: 'auto', 'fused' or 'by_stage'")
    if form == "auto":
        form = "fused"
    if init not in ("loaded", "static"):
        raise ValueError(f"init = {init!r} is not known: 'loaded' (mean friction loads included) or 'static'")
    n_out = int(round(duration * fs))
    n_steps = int(math.ceil((settle + duration) / dt))
    if max_steps is None:
        max_steps = int(n_steps * 1.1) + 16 if not adaptive else 20 * n_steps + 16
    if y0_offset is None:
        y0_offset = np.zeros(N_STATE)
    elif V.is_concrete(y0_offset) and np.shape(y0_offset) != (N_STATE,):
        raise ValueError(f"y0_offset has shape {np.shape(y0_offset)}; it needs shape ({N_STATE},): q (18), v (18), speed-error integral (1)")
    # NumPy when concrete: an eager JAX conversion is one more small program to compile
    y0_offset = (np if V.is_concrete(y0_offset) else jnp).asarray(y0_offset, dtype=float)
    if progress and solver == "rk4" and not adaptive and n_steps <= max_steps and V.is_concrete(gearbox, op, y0_offset):
        # in pieces, with a progress bar that needs no host callback (`_simulate_pieces`)
        resp = _simulate_pieces(gearbox, op, y0_offset, n_out=n_out, fs=float(fs), settle=float(settle),
                                dt=float(dt), init=init, form=form, sensor_filter=sensor_filter)
    else:
        run = _simulate_cached if V.is_concrete(gearbox, op, y0_offset) else _simulate
        resp = run(gearbox, op, y0_offset, n_out=n_out, fs=float(fs), settle=float(settle), dt=float(dt),
                         solver=solver, adaptive=adaptive, rtol=rtol, atol=atol, max_steps=int(max_steps),
                         progress=bool(progress), init=init, adjoint=adjoint, form=form,
                         sensor_filter=sensor_filter)
    if throw:
        if V.is_concrete(resp.status):
            code = Status(int(resp.status))
            if code != Status.ok:
                raise SimulationError(f"simulation with solver={solver!r}, dt={dt:g} s, max_steps={max_steps} "
                                      f"to t={settle + duration:g} s {code.message}")
        else:
            # one check per failure, so the message says which. Under vmap a point does not know
            # its index: `check_batch` on the batch of throw=False runs names it
            sensor = resp.sensor
            for code in (Status.invalid_input, Status.diverged, Status.max_steps):
                sensor = eqx.error_if(sensor, resp.status == int(code), f"simulation failed: it {code.message} (under "
                                      "jax.vmap: simulate with throw=False and pass the batch to gj.check_batch to "
                                      "have the failed batch index named)")
            resp = eqx.tree_at(lambda r: r.sensor, resp, sensor)
    return resp


# beyond this many batch points `check_batch` names the failure but not the index (its
# traced check holds one message per point and failure kind)
MAX_NAMED_POINTS = 100_000


def check_batch(response: Response) -> Response:
    """A batched `Response` (from `jax.vmap` of `simulate(..., throw=False)`) that raises a
    `SimulationError` naming the first failed batch index and why, or is returned as it is.

    Eagerly it raises at once, listing every failed index (up to 10) with its reason.
    Under `jit` the check is traced (`eqx.branched_error_if`), with one static message per
    batch point and failure kind, so it names the index of the first failure; a batch of
    more than `MAX_NAMED_POINTS` points says only what failed. `simulate(throw=True)`
    under `vmap` cannot name the index, as a point of the batch does not know it.
    """
    status = response.status
    shape = tuple(np.shape(status))
    codes = (Status.invalid_input, Status.diverged, Status.max_steps)
    if V.is_concrete(status):
        st = np.asarray(status)
        bad = np.argwhere(st != 0)
        if len(bad):
            where = [f"batch index {tuple(int(i) for i in b) if len(b) > 1 else int(b[0])}: it "
                     f"{Status(int(st[tuple(b)])).message}" for b in bad[:10]]
            more = f" (and {len(bad) - 10} more)" if len(bad) > 10 else ""
            raise SimulationError(f"{len(bad)} of {st.size} simulations of the batch failed{more}: " + "; ".join(where))
        return response
    n = int(np.prod(shape)) if shape else 1
    flat = jnp.reshape(status, (-1,))
    if n > MAX_NAMED_POINTS:
        sensor = response.sensor
        for code in codes:
            sensor = eqx.error_if(sensor, jnp.any(flat == int(code)),
                                  f"simulation failed at some point of a batch of {n}: it {code.message}")
        return eqx.tree_at(lambda r: r.sensor, response, sensor)
    failed = flat != 0
    first = jnp.argmax(failed)
    kind = jnp.argmax(jnp.stack([flat[first] == int(c) for c in codes]))
    msgs = [f"simulation failed at batch index "
            f"{tuple(int(i) for i in np.unravel_index(k, shape)) if len(shape) > 1 else k}: it {c.message}"
            for k in range(n) for c in codes]
    sensor = eqx.branched_error_if(response.sensor, jnp.any(failed), first * len(codes) + kind, msgs)
    return eqx.tree_at(lambda r: r.sensor, response, sensor)


def _setup(gearbox, op, y0_offset, init):
    """The model and its initial state (37,)."""
    model = build_model(gearbox, op)
    if init == "loaded":
        y0 = initial_state(model) + y0_offset
    else:
        y0 = jnp.concatenate([static_equilibrium(model), jnp.zeros(N_DOF + 1)]) + y0_offset
    return model, y0


SAMPLE_OFFSET = 1e-6  # samples are taken this share of a step after settle + k/fs (`_saved_times`)


def _saved_times(n_out, fs, settle, dt, extra=0):
    """The sample instants `settle + k/fs + SAMPLE_OFFSET dt`, k from `-extra` (samples a
    sensor filter needs beyond each end) to `n_out + extra - 1`.

    The offset keeps a sample off the step ends: where a saved time falls on the end of a
    fixed step to rounding (as every sample does at fs = 1/(m dt)), diffrax's checkpointed
    adjoint returned wrong gradients, while `jax.jacfwd` and central differences agreed: the
    2nd stage-1 harmonic of the thesis gearbox 0.35 % off after 0.05 s + 0.1 s, and in plain
    diffrax 0.7.2 a damped oscillator saved at 50 kHz with 5 us steps up to 18 % off in 16 of
    24 run lengths, none with the offset (tests/test_transforms.py checks the gearbox case).
    diffrax computes a step end to about an ulp of t (4.4e-16 s at 2 s), so 1e-6 of a step
    (5 ps at 5 us) clears it by four orders of magnitude for runs of seconds; the saved state
    moves by 1e-6 dt times its rate."""
    # NumPy constants (static arguments), so diffrax's check that they increase is decided at
    # trace time where it can be
    return settle + np.arange(-extra, n_out + extra) / fs + SAMPLE_OFFSET * dt


@eqx.filter_jit
def _simulate(gearbox, op, y0_offset, *, n_out, fs, settle, dt, solver, adaptive, rtol, atol, max_steps, progress,
              init="loaded", adjoint="auto", form="fused", sensor_filter="none"):
    import diffrax

    from .solvers import SOLVERS, RK4Unrolled

    model, y0 = _setup(gearbox, op, y0_offset, init)
    extra = _filter_margin(sensor_filter)
    ts = _saved_times(n_out, fs, settle, dt, extra)
    t1 = settle + (n_out + extra) / fs
    vector_field = FORMS[form][0]
    term = diffrax.ODETerm(vector_field)
    controller = diffrax.PIDController(rtol=rtol, atol=atol, dtmax=1e-4) if adaptive else diffrax.ConstantStepSize()
    stepper = RK4Unrolled() if solver == "rk4" and adjoint != "reverse" else SOLVERS[solver]()
    sol = diffrax.diffeqsolve(
        term, stepper, t0=0.0, t1=t1, dt0=dt, y0=y0, args=model,
        saveat=diffrax.SaveAt(ts=ts), stepsize_controller=controller, max_steps=max_steps,
        throw=False, progress_meter=solver_progress_meter(progress),
        adjoint=diffrax.ForwardMode() if adjoint == "forward" else diffrax.RecursiveCheckpointAdjoint(),
    )
    max_steps_hit = sol.result == diffrax.RESULTS.max_steps_reached
    failed = (sol.result != diffrax.RESULTS.successful) & ~max_steps_hit
    return _finish(gearbox, op, model, ts, sol.ys, max_steps_hit, failed, dt=dt, fs=fs, solver=solver,
                   adaptive=adaptive, form=form, sensor_filter=sensor_filter)


def _finish(gearbox, op, model, ts, ys, max_steps_hit, failed, *, dt, fs, solver, adaptive, form, sensor_filter="none"):
    """The `Response` from the saved states `ys` at `ts`: status, accelerations, sensor
    (`ts`, `ys` with the sensor filter's extra samples at each end)."""
    extra = _filter_margin(sensor_filter)
    q, v = ys[:, :N_DOF], ys[:, N_DOF:2 * N_DOF]
    # a finite but runaway state is also divergence: translations beyond 1 mm or
    # rotations beyond 10 rad from the nominal rotation are not gear vibration
    bad = (~jnp.all(jnp.isfinite(ys))) | (jnp.max(jnp.abs(q[:, 6:])) > 1e-3) | (jnp.max(jnp.abs(q[:, :6])) > 10.0)
    bad = bad | failed
    if not adaptive and solver == "rk4":  # a step beyond RK4's stability limit, 2 sqrt(2) on the imaginary axis, with 8 %
        # for the stiffness ripple: the contact law can hold such a run bounded, so test it directly
        w_max = jax.lax.stop_gradient(max_natural_frequency(model))
        bad = bad | (dt * w_max > 2.6)
    # after max_steps diffrax fills the unreached saves with inf: report max_steps first; bad
    # input before either (it makes the run diverge, and "reduce dt" would mislead)
    status = jnp.where(max_steps_hit, int(Status.max_steps), jnp.where(bad, int(Status.diverged), int(Status.ok)))
    status = jnp.where(invalid_input(gearbox, op), int(Status.invalid_input), status)
    # Replace a failed trajectory by zeros so no NaN leaks out (q, v, accelerations, sensor);
    # `status` says it failed.
    ok = status == 0
    q = jnp.where(ok, q, 0.0)
    v = jnp.where(ok, v, 0.0)
    ys_safe = jnp.where(ok, ys, 0.0)

    def acc_at(t, y):  # vmapped over the samples
        return FORMS[form][1](model, t, y[:N_DOF], y[N_DOF:2 * N_DOF], y[2 * N_DOF])[6:] / model.mass[6:]

    if sensor_filter == "sinc2":
        # the triangular mean of the acceleration over +-1/fs is exactly the second
        # difference of the displacement times fs^2; then the compensation FIR
        x = q[:, 6:]
        d2 = (x[2:] - 2.0 * x[1:-1] + x[:-2]) * (fs * fs)  # at the samples -(extra-1) .. n+extra-2
        c = sinc2_compensation()
        n = ts.shape[0] - 2 * extra
        acc = sum(float(c[k]) * d2[k:k + n] for k in range(len(c)))
        ts, q, v = ts[extra:ts.shape[0] - extra], q[extra:q.shape[0] - extra], v[extra:v.shape[0] - extra]
    else:
        # zeros too where the run failed: the forces at a zero state need not be finite (a NaN
        # parameter) nor zero (the load torque)
        acc = jnp.where(ok, jax.vmap(acc_at)(ts, ys_safe), 0.0)
    sensor = jnp.where(ok, gearbox.sensor.gain * acc @ gearbox.sensor.weights, 0.0)
    angle = model.omega_nom[None, :] * ts[:, None] + q[:, :6]
    f_mesh, f_shaft = frequencies(gearbox, op.speed)
    return Response(t=jnp.asarray(ts), q=q, v=v, acceleration=acc, shaft_angle=angle, sensor=sensor,
                    mesh_frequency=f_mesh, shaft_frequency=f_shaft, status=status, fs=fs, sensor_filter=sensor_filter)


# The same run in pieces, for a progress bar without host callbacks: `simulate(progress=True)`
# on concrete inputs with fixed RK4 steps. Each piece is one call of one compiled program
# (`_advance`), so the bar moves between calls and every program can go to the persistent
# compilation cache (`gearjax.workflows.runtime.use_compilation_cache`), which never stores
# a program holding a host callback such as diffrax's progress meter.
PIECES = 50  # pieces of a run with a progress bar (2 % each)

_setup_jit = eqx.filter_jit(_setup)


def _advance(model, y, t0, t1, dt0, ts, *, form, max_steps):
    """RK4 steps from `t0` to `t1` (s, traced) from state `y`, ceil((t1 - t0)/dt0) of them
    of equal size after a first of `dt0` (diffrax's `ConstantStepSize`), saving at `ts` (fixed
    length, inside [t0, t1]); returns (states at ts, state at t1, max_steps reached, other
    failure)."""
    import diffrax

    from .solvers import RK4Unrolled

    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(FORMS[form][0]), RK4Unrolled(), t0=t0, t1=t1, dt0=dt0, y0=y, args=model,
        saveat=diffrax.SaveAt(ts=ts, t1=True), stepsize_controller=diffrax.ConstantStepSize(), max_steps=max_steps,
        throw=False)
    hit = sol.result == diffrax.RESULTS.max_steps_reached
    return sol.ys[:-1], sol.ys[-1], hit, (sol.result != diffrax.RESULTS.successful) & ~hit


_advance_jit = eqx.filter_jit(_advance)
_finish_jit = eqx.filter_jit(_finish)
# the same, with their traced programs kept on disk beside the compilation cache
# (`gearjax._programs`), so a later process neither traces nor lowers them
_setup_cached = cached(_setup_jit, holds_checks=True)
_advance_cached = cached(_advance_jit, holds_checks=True)
_finish_cached = cached(_finish_jit, holds_checks=True)
_simulate_cached = cached(_simulate, holds_checks=True)


def _simulate_pieces(gearbox, op, y0_offset, *, n_out, fs, settle, dt, init, form, sensor_filter="none",
                     pieces=PIECES):
    """`_simulate` with `solver="rk4"`, fixed steps, in `pieces` calls with a progress bar:
    the same steps at the same times, so the same numbers to rounding
    (tests/test_transforms.py)."""
    from .._progress import progress_bar
    model, y0 = _setup_cached(gearbox, op, y0_offset, init)
    extra = _filter_margin(sensor_filter)
    ts = _saved_times(n_out, fs, settle, dt, extra)
    t1 = settle + (n_out + extra) / fs
    # diffrax's fixed steps of the whole run: ceil(t1/dt) steps of t1/N (`ConstantStepSize`);
    # each piece takes its share of them, with a first step 1e-12 longer than the others so
    # that diffrax's count ceil(span/dt0) is the intended one despite rounding (one step
    # more would shorten them all, a different integration)
    n_steps = int(np.ceil(t1 / np.nextafter(dt, np.inf)))
    pieces = max(1, min(int(pieces), n_steps))
    bounds = [k * n_steps // pieces for k in range(pieces + 1)]  # step counts at the piece ends
    t_ends = [t1 * b / n_steps for b in bounds[:-1]] + [t1]
    idx = np.searchsorted(ts, t_ends[1:-1], side="left")
    groups = np.split(np.arange(len(ts)), idx)  # the samples with t_k <= t < t_(k+1) (the last: <= t1)
    width = max(max(len(g) for g in groups), 1)
    steps_budget = max(b - a for a, b in zip(bounds, bounds[1:])) + 2  # `simulate` checked the total against max_steps
    bar = progress_bar(True, total=n_steps, desc="simulate (steps)")
    out, y, hit, failed = [], y0, False, False
    try:
        for k in range(pieces):
            g = groups[k]
            n_k = bounds[k + 1] - bounds[k]
            dt0 = (t_ends[k + 1] - t_ends[k]) / n_k * (1.0 + 1e-12)
            # pad to one length with the piece's end time, so one program serves every piece;
            # the times as arrays: as Python floats filter_jit would make them static and recompile
            # (NumPy arrays, and the pieces cut and joined in NumPy: eager JAX operations would
            # each be one more program to compile)
            tk = np.concatenate([ts[g], np.full(width - len(g), t_ends[k + 1])])
            ys_k, y, h, f = _advance_cached(model, y, *(np.asarray(x, dtype=np.float64)
                                                        for x in (t_ends[k], t_ends[k + 1], dt0, tk)),
                                            form=form, max_steps=steps_budget)
            out.append(np.asarray(ys_k)[:len(g)])
            hit, failed = hit | bool(h), failed | bool(f)
            bar.update(n_k)
    finally:
        bar.close()
    ys = np.concatenate(out)
    return _finish_cached(gearbox, op, model, ts, ys, np.asarray(hit), np.asarray(failed), dt=dt, fs=fs,
                          solver="rk4", adaptive=False, form=form, sensor_filter=sensor_filter)


def contact_summary(gearbox: Gearbox, op: OperatingPoint, response: Response, threshold: float = 0.999) -> dict:
    """How often the teeth of each stage separate in a simulation (`dynamics.contact_share`
    at every sample of `response`): **returns** `{"time_fraction": (2,), "mean_share_lost":
    (2,), "max_share_lost": (2,)}` with the fraction of samples at which less than
    `threshold` of the stage's contact-line length is in contact, and the mean and largest
    share of it out of contact (NumPy arrays, stage 1 then stage 2)."""
    from .dynamics import contact_share

    model = build_model(gearbox, op)
    share = np.asarray(jax.jit(jax.vmap(lambda t, q, v: contact_share(model, t, q, v)))(response.t, response.q, response.v))
    lost = 1.0 - share
    return {"time_fraction": np.mean(share < threshold, axis=0), "mean_share_lost": np.mean(lost, axis=0),
            "max_share_lost": np.max(lost, axis=0)}


__all__ = ["simulate", "contact_summary", "Response", "SimulationError", "Status", "Settings", "SOLVER_NAMES", "frequencies", "N_STATE"]
