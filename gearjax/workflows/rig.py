"""Calibration on the recordings of a real test rig (docs/guide/rig-calibration.md).

One `RigProblem` is fitted to many recordings at once: every run of a rig (speed, load
class, channel) shares the gearbox parameters, each measurement channel has its own
**transfer path** from the model's excitation to the sensor, and each load class ("High",
"Low": a rig whose loads are not quantified) has its own fitted load torque.

The model's signal for a channel is a weighted sum of the **dynamic bearing forces** of
the bodies the sensor sits next to, `F_k = k_k q_k + c_k v_k` (N) along the DOFs the
manifest names (e.g. `y_p1`: pinion 1's support along the line of action), and the sensor
reads `|G_c(f)| F(f)`. The transfer path `G_c` is a **log-gain spline**: `ln |G_c|` is
piecewise linear in `ln f` between `knots` log-spaced over the band of the target lines,
with a Gaussian smoothness prior of sd `smoothness_db` on each second difference of the
knot values (in dB). It is the housing's accelerance times the sensor sensitivity (V/N),
smoothed: a housing with modal density high enough that only its envelope shows over a
few lines per octave. A line at one speed predicts a line at another through it because
it is one function of frequency shared by every run.

The model's lines are read from the simulated steady state over the largest **integer
number of revolutions of the intermediate shaft** that fits the simulated duration, with a
rectangular window (`steady_lines`): the steady state of a model whose errors ride on the
input and intermediate shafts is periodic in that time, every mesh harmonic and every
+-1 sideband of both stages is a multiple of the intermediate shaft's frequency, and the
window leaks nothing from one line into another (a Hann window over 0.1 s leaked the
stage-2 harmonic into its +-f_r lines 1600 times above the error-free model's sideband).

A line two stages share (`2 f_m2 = f_m1` in a 16/48-24/40 box) is one measurement: the
model reads it once at its frequency, where both stages' contributions add in the
simulated signal. A measured line below `detect_ratio` times its noise floor is an upper
bound only (as in `calibrate.Problem`).

The fit is Levenberg-Marquardt on dB residuals, with the Jacobian of the simulation from
`jax.jacfwd` over the gearbox parameters and load torques, and the transfer path's part
exact (it is linear in the knot values). It starts from the transfer path that best fits
the start model (a linear least-squares solve), so the user does not guess a gain.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import parameters
from .._progress import progress_bar
from ..model.gearbox import TRANSLATION_NAMES, OperatingPoint
from ..model.simulate import Settings, frequencies, simulate
from .calibrate import covariance, fitted_parameters, start_values

DB = 20.0 / math.log(10.0)  # dB per neper


class ManifestError(ValueError):
    """A rig manifest is malformed or names something that does not exist."""


@dataclasses.dataclass(frozen=True)
class Channel:
    """A measurement channel: `name`, the recording `column` (index), and `force` {DOF:
    weight}, the bearing-force components (`TRANSLATION_NAMES`) whose weighted sum drives
    the sensor."""

    name: str
    column: int
    force: dict


@dataclasses.dataclass(frozen=True)
class Line:
    """One measured line of one run and channel: `stage`, `harmonic`, `sideband` (0, -1,
    +1), `amplitude` and `floor` (signal units), `frequency` (Hz, at the run's measured
    speed)."""

    stage: int
    harmonic: int
    sideband: int
    amplitude: float
    floor: float
    frequency: float


@dataclasses.dataclass(frozen=True)
class Run:
    """One recording: `file`, `case` (e.g. "healthy"), nominal `speed_hz` (the manifest's;
    what a hold-out groups by), `load` class, `speed_rpm` (measured by the tachometer),
    `oil_temp_c`, and per channel name its measured `lines` (tuple of `Line`)."""

    file: str
    case: str
    speed_hz: float
    load: str
    speed_rpm: float
    oil_temp_c: float
    lines: dict

    @property
    def label(self) -> str:
        return f"{self.case} {self.speed_hz:g} Hz {self.load}"


@dataclasses.dataclass
class Manifest:
    """A rig manifest (`load_manifest`): the gearbox file, the recordings' folder and
    format, the channels, the load classes {name: (start N m, prior mean, prior sd or
    None)}, and the runs (file, case, nominal speed, load class; not yet measured)."""

    path: Path
    gearbox: Path
    data: Path
    fs: float
    tach_channel: int
    ppr: int
    oil_temp_c: float
    uncertainty_db: float
    harmonics: int
    channels: tuple
    loads: dict
    entries: list
    priors: dict


def load_manifest(path) -> Manifest:
    """Read a rig manifest (TOML; the layout is in docs/guide/rig-calibration.md).
    Paths in it are relative to the manifest's folder. Raises `ManifestError` naming the
    key and what is allowed."""
    path = Path(path)
    try:
        d = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ManifestError(f"{path}: no such manifest file") from None
    except tomllib.TOMLDecodeError as e:
        raise ManifestError(f"{path}: not valid TOML: {e}") from None
    here = path.parent

    def need(table, key, where, kind=(int, float, str)):
        if key not in table:
            raise ManifestError(f"{path}: {where} needs '{key}'")
        v = table[key]
        if not isinstance(v, kind) or isinstance(v, bool):
            raise ManifestError(f"{path}: {where}.{key} = {v!r} has the wrong type")
        return v

    known = {"gearbox", "data", "fs_hz", "tach_channel", "ppr", "oil_temp_c", "uncertainty_db", "harmonics",
             "channel", "load", "run", "prior"}
    unknown = set(d) - known
    if unknown:
        raise ManifestError(f"{path}: unknown keys {sorted(unknown)}; allowed: {sorted(known)}")
    def only(table, allowed, where):
        extra = set(table) - set(allowed)
        if extra:
            raise ManifestError(f"{path}: {where}: unknown keys {sorted(extra)}; allowed: {sorted(allowed)}")

    for name, c in (d.get("channel") or {}).items():
        only(c, ("column", "force"), f"[channel.{name}]")
    for name, c in (d.get("load") or {}).items():
        only(c, ("start_nm", "prior_nm"), f"[load.{name}]")
    for i, r in enumerate(d.get("run") or []):
        only(r, ("file", "case", "speed_hz", "load"), f"[[run]] {i + 1}")
    gearbox = here / need(d, "gearbox", "the manifest", str)
    data = here / need(d, "data", "the manifest", str)
    if not gearbox.exists():
        raise ManifestError(f"{path}: gearbox = {d['gearbox']!r}: no such file ({gearbox})")
    if not data.is_dir():
        raise ManifestError(f"{path}: data = {d['data']!r}: no such folder ({data})")
    fs = float(need(d, "fs_hz", "the manifest", (int, float)))
    if not (math.isfinite(fs) and fs > 0):
        raise ManifestError(f"{path}: fs_hz = {fs!r} must be > 0 (Hz)")
    channels = []
    for name, c in (d.get("channel") or {}).items():
        col = need(c, "column", f"[channel.{name}]", int)
        force = c.get("force")
        if not isinstance(force, dict) or not force:
            raise ManifestError(f"{path}: [channel.{name}] needs force = {{DOF = weight, ...}} over {TRANSLATION_NAMES}")
        for k, w in force.items():
            if k not in TRANSLATION_NAMES:
                raise ManifestError(f"{path}: [channel.{name}] force names {k!r}; allowed: {TRANSLATION_NAMES}")
            if not isinstance(w, (int, float)) or isinstance(w, bool) or not math.isfinite(w):
                raise ManifestError(f"{path}: [channel.{name}] force.{k} = {w!r} must be a finite number")
        channels.append(Channel(name, int(col), {k: float(w) for k, w in force.items()}))
    if not channels:
        raise ManifestError(f"{path}: no [channel.NAME] table: name at least one measurement channel")
    loads = {}
    for name, c in (d.get("load") or {}).items():
        start = float(need(c, "start_nm", f"[load.{name}]", (int, float)))
        if not (math.isfinite(start) and start > 0):
            raise ManifestError(f"{path}: [load.{name}] start_nm = {start!r} must be > 0 (N m on the output shaft)")
        prior = c.get("prior_nm")
        if prior is not None and not (isinstance(prior, list) and len(prior) == 2 and prior[1] > 0):
            raise ManifestError(f"{path}: [load.{name}] prior_nm = {prior!r} must be [mean, sd] in N m, sd > 0")
        loads[name] = (start, *(prior or (None, None)))
    entries = []
    for i, r in enumerate(d.get("run") or []):
        where = f"[[run]] {i + 1}"
        f = need(r, "file", where, str)
        if not (data / f).exists():
            raise ManifestError(f"{path}: {where}: file {f!r} is not in {data}")
        load = need(r, "load", where, str)
        if load not in loads:
            raise ManifestError(f"{path}: {where}: load = {load!r} is not a [load.NAME] class ({sorted(loads)})")
        entries.append({"file": f, "case": str(r.get("case", "healthy")), "load": load,
                        "speed_hz": float(need(r, "speed_hz", where, (int, float)))})
    if not entries:
        raise ManifestError(f"{path}: no [[run]] entries")
    priors = {}
    for name, v in (d.get("prior") or {}).items():
        parameters.get(name)
        if not (isinstance(v, list) and len(v) == 2 and v[1] > 0):
            raise ManifestError(f"{path}: [prior] {name} = {v!r} must be [mean, sd] in the parameter's unit, sd > 0")
        priors[name] = (float(v[0]), float(v[1]))
    return Manifest(path, gearbox, data, fs, int(d.get("tach_channel", -1)), int(d.get("ppr", 1)),
                    float(d.get("oil_temp_c", 40.0)), float(d.get("uncertainty_db", 1.0)), int(d.get("harmonics", 3)),
                    tuple(channels), loads, entries, priors)


def measure(manifest: Manifest, select=None, progress: bool = True) -> list:
    """Measure the runs of `manifest` (those for which `select(entry)` is true): each
    channel's 1x..Hx mesh harmonics of both stages and their +-1 sidebands, order-tracked
    with the tachometer (the analysis of `gearjax spectrum`), with the noise floor beside
    each line. The stage-2 harmonic that falls on a stage-1 harmonic is kept once, as the
    stage-1 line. **Returns** a list of `Run`."""
    from ..files.gearbox_file import load_gearbox
    from ..files.recording import load_recording, spectrum_analysis

    gb, _ = load_gearbox(manifest.gearbox)
    s1, s2 = gb.stages
    teeth = (s1.z_p, s2.z_p)
    ratio = (1.0, s1.z_p / s1.z_g)
    entries = [e for e in manifest.entries if select is None or select(e)]
    bar = progress_bar(progress, len(entries), "measure")
    runs = []
    for e in entries:
        rec = load_recording(manifest.data / e["file"], fs=manifest.fs, tach_channel=manifest.tach_channel,
                             ppr=manifest.ppr, channels=[c.column for c in manifest.channels])
        lines = {}
        f0 = None
        for ci, ch in enumerate(manifest.channels):
            ml, fm, fr, _, _ = spectrum_analysis(rec, ci, teeth, ratio, manifest.harmonics)
            f0 = float(fr[0])
            out = []
            for s in range(2):
                for i in range(manifest.harmonics):
                    f = float(ml.harmonic_frequency[s, i])
                    shared = s == 1 and any(abs(f - float(x)) < 1e-6 * f for x in np.ravel(ml.harmonic_frequency[0]))
                    if not shared:
                        out.append(Line(s + 1, i + 1, 0, float(ml.harmonics[s, i]), float(ml.harmonic_floor[s, i]), f))
                    for k, sb in enumerate((-1, 1)):
                        out.append(Line(s + 1, i + 1, sb, float(ml.sidebands[s, i, 0, k]),
                                        float(ml.sideband_floor[s, i, 0, k]), float(ml.sideband_frequency[s, i, 0, k])))
            lines[ch.name] = tuple(out)
        runs.append(Run(e["file"], e["case"], e["speed_hz"], e["load"], f0 * 60.0, manifest.oil_temp_c, lines))
        bar.update(1)
    bar.close()
    return runs


def steady_lines(x, fs, f, n_window):
    """Amplitudes of the lines at frequencies `f` (Hz, (L,)) of the signal `x` (n,) over its
    first `n_window` samples (traceable) with a rectangular window: exact, with no leakage
    between lines, when the window holds an integer number of periods of every line."""
    n = x.shape[-1]
    m = (jnp.arange(n) < n_window).astype(x.dtype)
    xm = (x - jnp.sum(x * m) / n_window) * m
    ph = 2 * jnp.pi * f[:, None] * (jnp.arange(n)[None, :] / fs)
    re, im = jnp.cos(ph) @ xm, jnp.sin(ph) @ xm
    return 2.0 * jnp.sqrt(re**2 + im**2 + 1e-300) / n_window


def steady_phasors(x, fs, f, n_window):
    """Complex amplitudes `A e^{i phi}` of the lines at frequencies `f` (Hz, (L,)) of the
    signals `x` (n, D) over their first `n_window` samples, as `steady_lines` reads them
    (rectangular window, mean removed; `abs` of a phasor is `steady_lines`' amplitude):
    a line `A cos(2 pi f t + phi)` of the samples at t = k / fs gives `A e^{i phi}`.
    **Returns** (L, D) complex."""
    n = x.shape[0]
    m = (jnp.arange(n) < n_window).astype(x.dtype)
    xm = (x - jnp.sum(x * m[:, None], axis=0) / n_window) * m[:, None]
    ph = 2 * jnp.pi * f[:, None] * (jnp.arange(n)[None, :] / fs)
    return (2.0 / n_window) * (jnp.cos(ph) @ xm - 1j * (jnp.sin(ph) @ xm))


@dataclasses.dataclass(frozen=True)
class TransferPath:
    """Log-gain spline of each channel: `knots` (K,) Hz, log-spaced; `ln |G|` piecewise
    linear in `ln f` between them, constant beyond."""

    knots: np.ndarray

    @classmethod
    def spanning(cls, frequencies, n_knots: int = 8, margin: float = 1.05):
        f = np.asarray(frequencies, float)
        if not (isinstance(n_knots, int) and n_knots >= 2):
            raise ValueError(f"n_knots = {n_knots!r}: the transfer path needs an integer >= 2 knots")
        return cls(np.geomspace(f.min() / margin, f.max() * margin, n_knots))

    def weights(self, f):
        """(N, K) interpolation weights of `ln |G|` at the frequencies `f` (N,)."""
        lk, lf = np.log(self.knots), np.log(np.clip(np.asarray(f, float), self.knots[0], self.knots[-1]))
        j = np.clip(np.searchsorted(lk, lf) - 1, 0, len(lk) - 2)
        t = (lf - lk[j]) / (lk[j + 1] - lk[j])
        W = np.zeros((len(lf), len(lk)))
        W[np.arange(len(lf)), j] = 1 - t
        W[np.arange(len(lf)), j + 1] = t
        return W


class RigProblem:
    """A joint calibration over the `runs` (from `measure`) of one gearbox configuration.

    **Arguments:** `gearbox` the start (and everything held fixed); `runs`; `channels`
    (`Channel`, from the manifest); `names` registry parameters shared by every run;
    `loads` {class: (start N m, prior mean or None, prior sd or None)}; `priors` {name:
    (mean, sd)} on physical values; `settings` (the simulated duration must hold one
    revolution of the intermediate shaft at the slowest run); `transfer` a `TransferPath`
    (default: 8 knots over the lines' band); `smoothness_db` the prior sd of each second
    difference of a channel's knot values (dB); `detect_ratio`; `fit_loads`,
    `fit_transfer` (False: hold them at `load_values` {class: N m} / `transfer_values`
    (C, K) ln-gains, e.g. a healthy fit's, when only a fault is fitted).

    The coordinates `theta` are: the registry parameters (their transforms), the log of
    each load class's torque, then the ln-gains of each channel's knots."""

    def __init__(self, gearbox, runs, channels, names=(), loads=None, priors=None, settings: Settings = None,
                 transfer: TransferPath | None = None, smoothness_db: float = 3.0, detect_ratio: float = 2.0,
                 uncertainty_db: float = 1.0, fit_loads: bool = True, fit_transfer: bool = True, load_values=None,
                 transfer_values=None):
        if not runs:
            raise ValueError("RigProblem needs at least one run")
        self.gearbox, self.runs, self.channels = gearbox, list(runs), tuple(channels)
        self.settings = settings or Settings(duration=0.105, settle=0.05, dt=1e-5)
        self.names = fitted_parameters(names) if names else ()
        self._params = parameters.fit_entries(self.names, gearbox)
        self.priors = dict(priors or {})
        for n in self.priors:
            if n not in self.names:
                raise ValueError(f"prior on {n!r}, which is not fitted ({self.names})")
        classes = sorted({r.load for r in self.runs})
        loads = dict(loads or {})
        for c in classes:
            if c not in loads and not (load_values and c in load_values):
                raise ValueError(f"load class {c!r} of the runs has no start value: give loads[{c!r}] = (N m, ...)")
        self.load_classes = tuple(classes)
        self.loads = {c: loads[c] if c in loads else (load_values[c], None, None) for c in classes}
        self.fit_loads, self.fit_transfer = bool(fit_loads), bool(fit_transfer)
        self.smoothness_db, self.detect_ratio, self.uncertainty_db = float(smoothness_db), float(detect_ratio), float(
            uncertainty_db)
        # the simulations: one per (measured speed, load class)
        keys = []
        for r in self.runs:
            k = (round(r.speed_rpm, 3), r.load, r.oil_temp_c)
            if k not in keys:
                keys.append(k)
        self.sim_keys = keys
        self._ops = jax.tree_util.tree_map(lambda *x: jnp.stack(x),
                                           *[OperatingPoint.from_human(s, self.loads[c][0], t) for s, c, t in keys])
        self._sim_class = np.array([self.load_classes.index(c) for _, c, _ in keys])
        op0 = OperatingPoint.from_human(keys[0][0], 1.0, keys[0][2])
        self.start = start_values(gearbox, op0, self.names)
        # the line specs every simulation reads (stage, harmonic, sideband), and the targets
        # the full set of (stage, harmonic, sideband) up to the largest named, so that problems
        # over other runs of the same rig share one compiled simulation
        every = [(ln.harmonic, abs(ln.sideband)) for r in self.runs for c in r.lines.values() for ln in c]
        if not every:
            raise ValueError("the runs hold no lines to fit")
        h_max, s_max = max(x[0] for x in every), max(x[1] for x in every)
        specs = [(st, h, sb) for st in (1, 2) for h in range(1, h_max + 1) for sb in range(-s_max, s_max + 1)]
        rows = []
        for ri, r in enumerate(self.runs):
            si = keys.index((round(r.speed_rpm, 3), r.load, r.oil_temp_c))
            for ci, ch in enumerate(self.channels):
                if ch.name not in r.lines:
                    raise ValueError(f"run {r.file} has no lines for channel {ch.name!r}")
                for ln in r.lines[ch.name]:
                    rows.append((ri, si, ci, specs.index((ln.stage, ln.harmonic, ln.sideband)), ln))
        self.specs = tuple(specs)
        self.run_index = np.array([x[0] for x in rows])
        self.sim_index = np.array([x[1] for x in rows])
        self.channel_index = np.array([x[2] for x in rows])
        self.spec_index = np.array([x[3] for x in rows])
        self.lines = [x[4] for x in rows]
        self.amplitude = np.array([ln.amplitude for ln in self.lines])
        self.floor = np.array([ln.floor for ln in self.lines])
        self.frequency = np.array([ln.frequency for ln in self.lines])
        if np.any(~(self.amplitude > 0)) or np.any(~np.isfinite(self.amplitude)):
            raise ValueError("a measured line amplitude is not a finite number > 0")
        self.upper = self.amplitude < self.detect_ratio * self.floor
        self.ref_db = DB * np.log(np.where(self.upper, self.detect_ratio * self.floor, self.amplitude))
        self.transfer = transfer or TransferPath.spanning(self.frequency)
        self.W = self.transfer.weights(self.frequency)
        K = len(self.transfer.knots)
        self.transfer_values = None if transfer_values is None else np.asarray(transfer_values, float).reshape(
            len(self.channels), K)
        if not self.fit_transfer and self.transfer_values is None:
            raise ValueError("fit_transfer=False needs transfer_values (C, K) to hold the transfer path at")
        self.load_values = dict(load_values or {})
        if not self.fit_loads:
            missing = [c for c in classes if c not in self.load_values]
            if missing:
                raise ValueError(f"fit_loads=False needs load_values for {missing}")
        self._check_window()
        self._Wc = np.zeros((len(self.channels), 12))
        for ci, ch in enumerate(self.channels):
            for n, w in ch.force.items():
                self._Wc[ci, TRANSLATION_NAMES.index(n)] = w
        st = self.settings
        self._static = dict(names=self.names, specs=self.specs, times=(st.duration, st.settle, st.dt, st.fs))
        self._jit_logamp = self._log_amplitudes
        self._jit_jac = self._jacobian

    # --- layout of theta
    @property
    def n_phys(self):
        return len(self.names)

    @property
    def n_load(self):
        return len(self.load_classes) if self.fit_loads else 0

    @property
    def n_sim(self):
        return self.n_phys + self.n_load

    @property
    def n_transfer(self):
        return len(self.channels) * len(self.transfer.knots) if self.fit_transfer else 0

    def _check_window(self):
        s = self.settings
        for sp, _, _ in self.sim_keys:
            _, f_shaft = frequencies(self.gearbox, sp * 2 * math.pi / 60)
            T = 1.0 / float(f_shaft[1])
            if s.duration < T:
                raise ValueError(f"Settings.duration = {s.duration:g} s is shorter than one revolution of the "
                                 f"intermediate shaft at {sp:.0f} rpm ({T:.4g} s): the model's lines need a whole "
                                 "revolution to be read without leakage; raise the duration")

    # --- the model
    def gearbox_at(self, theta):
        """The gearbox with the registry parameters of `theta` applied (traceable)."""
        return _gearbox_at(self.gearbox, self.names, jnp.asarray(theta)[:self.n_phys])

    def load_torques(self, theta):
        """(classes,) load torques (N m)."""
        if self.fit_loads:
            return jnp.exp(theta[self.n_phys:self.n_sim])
        return jnp.array([self.load_values[c] for c in self.load_classes])

    def ln_gains(self, theta):
        """(C, K) ln |G| of each channel at its knots."""
        if self.fit_transfer:
            return theta[self.n_sim:].reshape(len(self.channels), len(self.transfer.knots))
        return jnp.asarray(self.transfer_values)

    def _log_amplitudes(self, theta):
        """ln of the model's bearing-force line amplitudes (N,) (N) at every target, and
        whether a simulation failed (through the module's shared compiled function)."""
        th = jnp.asarray(theta)
        LA, failed = _lines(*self._sim_args(th), **self._static)
        return LA[self.sim_index, self.channel_index, self.spec_index], failed

    def bearing_force_phasors(self, theta) -> np.ndarray:
        """(S, 12, L) complex amplitudes (N) of the 12 bearing-force components
        (`TRANSLATION_NAMES`) at every simulation (`sim_keys`) and line spec (`specs`), read
        over the same window as the channels (`steady_phasors`). A channel's model line is
        `abs` of the weighted sum of these with its `force` weights, so a sensor that reads
        another mix of the bearing forces can be tried without simulating again. Raises
        RuntimeError when a simulation failed."""
        args = self._sim_args(theta)[:-1]
        Z, failed = _phasors(*args, **self._static)
        if bool(failed):
            raise RuntimeError("a simulation of this problem failed at these parameters (diverged or ran out of steps); "
                               "move the stiffness or damping back into a stable range")
        return np.asarray(Z)

    def _sim_args(self, theta):
        th = jnp.asarray(theta)
        log_t = th[self.n_phys:self.n_sim] if self.fit_loads else jnp.log(self.load_torques(th))
        return (th[:self.n_phys], log_t, self.gearbox, self._ops.speed, self._ops.oil_temperature,
                jnp.asarray(self._sim_class), jnp.asarray(self._Wc))

    def _jacobian(self, theta):
        """(N, n_sim) d ln A / d (registry coordinates, log load torques)."""
        args = self._sim_args(theta)
        Jp, Jl = _lines_jac(*args, fit_loads=self.fit_loads, **self._static)
        J = jnp.concatenate([Jp, Jl], axis=-1) if self.fit_loads else Jp
        return J[self.sim_index, self.channel_index, self.spec_index]

    def model_db(self, theta):
        """Model amplitudes in dB re 1 (signal units) at every target, and a failure flag."""
        la, failed = self._jit_logamp(jnp.asarray(theta))
        g = self.ln_gains(jnp.asarray(theta))
        lg = jnp.sum(jnp.asarray(self.W) * g[self.channel_index], axis=1)
        return np.asarray(DB * (la + lg)), bool(failed)

    def model_db_jacobian(self, theta) -> np.ndarray:
        """(N, n) derivative of `model_db` at every target over theta's coordinates
        (registry coordinates, ln load torques, ln-gain knots; the fitted ones only)."""
        th = jnp.asarray(theta, dtype=float)
        J = np.zeros((len(self.amplitude), self.n_sim + self.n_transfer))
        if self.n_sim:
            J[:, :self.n_sim] = DB * np.asarray(self._jit_jac(th))
        if self.fit_transfer:
            K = len(self.transfer.knots)
            cols = self.n_sim + self.channel_index[:, None] * K + np.arange(K)[None, :]
            J[np.arange(len(J))[:, None], cols] = DB * self.W
        return J

    def amplitudes(self, theta):
        """Model amplitudes (signal units) at every target."""
        db, failed = self.model_db(theta)
        if failed:
            raise RuntimeError("a simulation of this problem failed at these parameters (diverged or ran out of steps); "
                               "move the stiffness or damping back into a stable range")
        return 10 ** (db / 20)

    # --- residuals and Jacobian
    def _prior_terms(self, theta):
        th = jnp.asarray(theta)
        rows = []
        if self.priors:
            p = {pp.name: pp.to_value(th[i]) for i, pp in enumerate(self._params)}
            rows += [(p[n] - m) / sd for n, (m, sd) in self.priors.items()]
        if self.fit_loads:
            T = self.load_torques(th)
            rows += [(T[i] - self.loads[c][1]) / self.loads[c][2] for i, c in enumerate(self.load_classes)
                     if self.loads[c][1] is not None]
        return jnp.stack(rows) if rows else jnp.zeros(0)

    def _smooth_rows(self):
        """(R, n_theta) the smoothness prior's rows (linear in theta)."""
        if not self.fit_transfer:
            return np.zeros((0, self.n_sim + self.n_transfer))
        K, C = len(self.transfer.knots), len(self.channels)
        D = np.zeros((K - 2, K))
        for j in range(K - 2):
            D[j, j:j + 3] = (1.0, -2.0, 1.0)
        rows = np.zeros((C * (K - 2), self.n_sim + C * K))
        for c in range(C):
            rows[c * (K - 2):(c + 1) * (K - 2), self.n_sim + c * K:self.n_sim + (c + 1) * K] = DB * D / self.smoothness_db
        return rows

    def line_residuals_db(self, la, ln_gains):
        """Model - measured (dB) at every target, from the model's ln bearing-force line
        amplitudes `la` (N,) and the transfer path's ln-gains (C, K) or (C*K,); an upper
        bound counts only where the model exceeds it (0 elsewhere). **Returns** `(r (N,),
        active (N,) bool)`."""
        g = np.asarray(ln_gains).reshape(len(self.channels), len(self.transfer.knots))
        mdb = DB * (np.asarray(la) + np.sum(np.asarray(self.W) * g[self.channel_index], axis=1))
        r = mdb - self.ref_db
        active = ~self.upper | (r > 0)
        return np.where(active, r, 0.0), active

    def residuals_and_jacobian(self, theta, jacobian: bool = True, log_amplitudes=None):
        """Weighted residuals (targets, then priors, then smoothness rows) and their
        Jacobian over theta (None when `jacobian` is False); a failed simulation gives
        residuals of 1e3 so the optimiser backs off. `log_amplitudes` (la, failed): the
        model's lines at `theta` when already simulated (`grid_start`)."""
        theta = jnp.asarray(theta, dtype=float)
        la, failed = self._jit_logamp(theta) if log_amplitudes is None else log_amplitudes
        Wg = np.asarray(self.W)
        r, active = self.line_residuals_db(la, self.ln_gains(theta))
        r = r / self.uncertainty_db
        pri = np.asarray(self._prior_terms(theta))
        S = self._smooth_rows()
        sm = S[:, self.n_sim:] @ np.asarray(theta[self.n_sim:]) if S.size else np.zeros(0)
        res = np.concatenate([r, pri, sm])
        if bool(failed):
            res = np.full_like(res, 1e3)
        if not jacobian:
            return res, None
        n = self.n_sim + self.n_transfer
        J = np.zeros((len(res), n))
        if self.n_sim:
            Js = np.asarray(self._jit_jac(theta))
            J[:len(r), :self.n_sim] = DB * Js / self.uncertainty_db
        if self.fit_transfer:
            K = len(self.transfer.knots)
            for k in range(len(r)):
                c = self.channel_index[k]
                J[k, self.n_sim + c * K:self.n_sim + (c + 1) * K] = DB * Wg[k] / self.uncertainty_db
        J[:len(r)] *= active[:, None]
        if len(pri):
            J[len(r):len(r) + len(pri)] = np.asarray(jax.jacfwd(self._prior_terms)(theta))
        J[len(r) + len(pri):] = S
        return res, J

    # --- start values
    def theta_phys0(self):
        return np.array([p.to_theta(self.start[p.name]) for p in self._params], float)

    def theta0(self):
        """Start: the gearbox's values, the load classes' start torques, and the transfer
        path that best fits the start model (linear least squares with the smoothness
        prior)."""
        th = np.concatenate([self.theta_phys0(),
                             np.log([self.loads[c][0] for c in self.load_classes]) if self.fit_loads else []])
        if not self.fit_transfer:
            return th
        la, _ = self._jit_logamp(jnp.asarray(np.concatenate([th, np.zeros(self.n_transfer)])))
        g = self.solve_transfer(la)
        return np.concatenate([th, g])

    def solve_transfer(self, la, g_prev=None):
        """(C*K,) the ln-gains that best fit the measured lines given the model's ln
        force amplitudes `la` (N,): linear least squares with the smoothness prior, over the
        detected lines and the upper bounds the model would exceed (an active set, started
        from `g_prev`'s and refined until it stops changing)."""
        K, C = len(self.transfer.knots), len(self.channels)
        need = (self.ref_db - DB * np.asarray(la)) / self.uncertainty_db
        A = np.zeros((len(need), C * K))
        A[np.arange(len(need))[:, None], self.channel_index[:, None] * K + np.arange(K)[None, :]] = (
            DB * self.W / self.uncertainty_db)
        S = self._smooth_rows()[:, self.n_sim:]
        active = ~self.upper
        if g_prev is not None and len(g_prev):
            active = active | (A @ g_prev > need)
        for _ in range(10):
            g = np.linalg.lstsq(np.vstack([A[active], S]), np.concatenate([need[active], np.zeros(len(S))]),
                                rcond=None)[0]
            new = ~self.upper | (A @ g > need)
            if np.array_equal(new, active):
                break
            active = new
        return g

    def with_runs(self, runs, **kw):
        """A problem over other `runs` with this one's gearbox, parameters, channels, load
        classes, priors, settings and transfer-path knots (for `predict`)."""
        args = dict(names=self.names, loads=self.loads, priors=self.priors, settings=self.settings,
                    transfer=self.transfer, smoothness_db=self.smoothness_db, detect_ratio=self.detect_ratio,
                    uncertainty_db=self.uncertainty_db, fit_loads=self.fit_loads, fit_transfer=self.fit_transfer,
                    load_values=self.load_values or None, transfer_values=self.transfer_values)
        args.update(kw)
        return RigProblem(self.gearbox, runs, self.channels, **args)

    def coordinate_names(self) -> list:
        """What each coordinate of `theta` is: the registry parameters, `ln load_nm[CLASS]`
        (when fitted), `ln|G| CHANNEL KNOT Hz` (when fitted)."""
        loads = [f"ln load_nm[{c}]" for c in self.load_classes] if self.fit_loads else []
        gains = [f"ln|G| {c.name} {k:.0f} Hz" for c in self.channels for k in self.transfer.knots] if (
            self.fit_transfer) else []
        return list(self.names) + loads + gains

    def value_names(self) -> list:
        """Names of `physical`'s entries: the registry parameters, then `load_nm[CLASS]`."""
        return list(self.names) + [f"load_nm[{c}]" for c in self.load_classes]

    def physical(self, theta):
        """(P + classes,) physical values at `theta` (traceable): the registry parameters in
        human units, then the load torques (N m)."""
        th = jnp.asarray(theta)
        v = [p.to_value(th[i]) for i, p in enumerate(self._params)]
        return jnp.concatenate([jnp.asarray(v, dtype=float).reshape(-1), self.load_torques(th)])

    def describe(self, theta) -> dict:
        """`physical` as {name: value}."""
        return dict(zip(self.value_names(), np.asarray(self.physical(theta)).tolist()))


def _gearbox_at(gearbox, names, theta_phys):
    gb, op = gearbox, OperatingPoint.from_human(1000.0, 1.0, 40.0)
    for i, n in enumerate(names):
        p = parameters.resolve(n, gearbox)
        gb, op = p.apply(gb, op, p.to_value(theta_phys[i]))
    return gb


def _simulated_lines(theta_phys, log_loads, gearbox, speed, oil, sim_class, names, specs, times, read):
    """`read(F, fs, f, n_window)` of every simulation (vmapped), F (n, 12) its bearing forces
    on the bodies, f (L,) the frequencies of the line specs and n_window the samples of the
    largest integer number of intermediate-shaft revolutions; and whether a simulation
    failed."""
    duration, settle, dt, fs = times
    gb = _gearbox_at(gearbox, names, theta_phys)
    ops = OperatingPoint(speed, jnp.exp(log_loads)[sim_class], oil)
    sp = np.array(specs)
    kb = jnp.stack([b.stiffness for b in gb.bearings]).reshape(12)
    cb = jnp.stack([b.damping for b in gb.bearings]).reshape(12)

    def one(op):
        # the bearing forces read the states; the sensor filter would only add samples
        r = simulate(gb, op, duration=duration, settle=settle, dt=dt, fs=fs, adjoint="forward", throw=False,
                     form="fused", sensor_filter="none")
        F = r.q[:, 6:] * kb + r.v[:, 6:] * cb  # (n, 12) bearing forces on the bodies
        fm, fsh = r.mesh_frequency, r.shaft_frequency
        pin_shaft = jnp.stack([fsh[0], fsh[1]])
        f = sp[:, 1] * fm[sp[:, 0] - 1] + sp[:, 2] * pin_shaft[sp[:, 0] - 1]
        n_rev = jnp.floor(duration * fsh[1] + 1e-9)
        n_win = jnp.round(n_rev / fsh[1] * r.fs)
        return read(F, r.fs, f, n_win), r.status

    out, status = jax.vmap(one)(ops)
    return out, jnp.any(status != 0)


def _lines_impl(theta_phys, log_loads, gearbox, speed, oil, sim_class, Wc, names, specs, times):
    """(S, C, L) ln line amplitudes of every simulation, channel and line spec, and whether
    a simulation failed. Module level, so problems of one structure share its compilation."""

    def read(F, fs, f, n_win):
        x = F @ Wc.T  # (n, C)
        return jnp.log(jax.vmap(lambda xc: steady_lines(xc, fs, f, n_win), in_axes=1)(x))  # (C, L)

    return _simulated_lines(theta_phys, log_loads, gearbox, speed, oil, sim_class, names, specs, times, read)


_lines = jax.jit(_lines_impl, static_argnames=("names", "specs", "times"))


@functools.partial(jax.jit, static_argnames=("names", "specs", "times"))
def _phasors(theta_phys, log_loads, gearbox, speed, oil, sim_class, names, specs, times):
    """(S, 12, L) complex phasors of the 12 bearing forces at every simulation and line spec
    (`RigProblem.bearing_force_phasors`), read as `_lines_impl` reads the channels."""
    return _simulated_lines(theta_phys, log_loads, gearbox, speed, oil, sim_class, names, specs, times,
                            lambda F, fs, f, n_win: steady_phasors(F, fs, f, n_win).T)


@functools.partial(jax.jit, static_argnames=("names", "specs", "times", "fit_loads"))
def _lines_jac(theta_phys, log_loads, gearbox, speed, oil, sim_class, Wc, names, specs, times, fit_loads):
    def f(tp, ll):
        return _lines_impl(tp, ll, gearbox, speed, oil, sim_class, Wc, names, specs, times)[0]

    if fit_loads:
        return jax.jacfwd(f, argnums=(0, 1))(theta_phys, log_loads)
    return jax.jacfwd(f, argnums=0)(theta_phys, log_loads), None


@dataclasses.dataclass
class RigResult:
    """A fitted `RigProblem`: `theta`, `values` (physical, by name; loads as
    `load_nm[CLASS]`), `std_errors` (same keys), `determined` (by name: the standard error
    in the unconstrained coordinate under the parameter's `determined_se`, 0.5 for loads),
    `prior_held` (by name: the data narrow the prior's sd by less than 30 %: a prior, not
    the data, holds the value), `at_bound` (by name), `transfer_db` (C, K) and
    `transfer_se_db` (C, K), `residuals_db` (per target, model - measured; 0 for an upper
    bound the model respects), `model` (amplitudes), `loss`, `iterations`, `history`,
    `condition`, `message`, `grid` (the start grid's table, `grid_start`, or None),
    `covariance` (n, n) of theta's coordinates for the line uncertainty the problem
    assumes (`calibrate.covariance`; None for a result built by hand), `residual_sd_db`
    (`residual_sd_db`: the misfit left on the detected lines, at least the line
    uncertainty; NaN with no more detected lines than coordinates) and
    `std_errors_at_uncertainty` (by name).

    Standard errors: `std_errors` and `transfer_se_db` weight every line at the residual
    sd s and the priors at their own sd, so they carry the misfit the model leaves (as
    `scipy.optimize.curve_fit` scales its covariance by the reduced chi-square, but with
    the priors kept); where s is the line uncertainty (a model that fits to its noise) they
    are those of `covariance`. `std_errors_at_uncertainty` are those of `covariance`, for
    lines as uncertain as `uncertainty_db` says, and `determined` and `prior_held` are
    judged on them: whether the data can determine a parameter at all, apart from how
    well this model fits them."""

    theta: np.ndarray
    values: dict
    std_errors: dict
    determined: dict
    prior_held: dict
    at_bound: dict
    transfer_db: np.ndarray
    transfer_se_db: np.ndarray
    residuals_db: np.ndarray
    model: np.ndarray
    loss: float
    iterations: int
    history: list
    condition: float
    message: str
    grid: dict | None = None
    covariance: np.ndarray | None = None
    residual_sd_db: float = math.nan
    std_errors_at_uncertainty: dict | None = None

    def rms_db(self, problem, detected_only: bool = True) -> float:
        m = ~problem.upper if detected_only else np.ones(len(self.residuals_db), bool)
        return float(np.sqrt(np.mean(self.residuals_db[m] ** 2))) if m.any() else float("nan")


def grid_values(problem: RigProblem, name: str, n: int) -> np.ndarray:
    """`n` values of the fitted parameter `name` (human units) at the centres of `n` equal
    cells of its fit range (a bounded, "logit" parameter: the gearbox file's `[ranges]`)."""
    if name not in problem.names:
        raise ValueError(f"grid over {name!r}, which is not fitted ({', '.join(problem.names)})")
    p = problem._params[problem.names.index(name)]
    if p.fit != "logit":
        raise ValueError(f"grid over {name!r}: a start grid needs a parameter fitted within a range (a logit one, "
                         f"e.g. a macro-geometry value with a [ranges] entry); {name} is fitted on a {p.fit} scale")
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 2):
        raise ValueError(f"grid over {name!r}: {n!r} points; give an integer >= 2")
    lo, hi = p._range()
    return lo + (hi - lo) * (np.arange(n) + 0.5) / n


def grid_start(problem: RigProblem, grid: dict, theta0=None, progress: bool = True) -> tuple:
    """The best start of a fit among a grid of values of bounded parameters, for a loss
    with several minima (the helix angle sets the overlap ratio, and each mesh harmonic
    goes through zeros of a sinc-like factor of it, `docs/guide/rig-calibration.md`).

    `grid` {name: n points (`grid_values`) or a sequence of human values}; the other
    coordinates stay at `theta0` (default `problem.theta0()`). At every grid point the
    model is simulated through the fit's own compiled function (every run's simulation of
    that point in one vmapped call; no new compilation), its transfer path solved
    (variable projection) and its loss computed. The grid points run one after another:
    a vmap over them as well wedged XLA:CPU's thread pool on the 2-core development
    machine (jaxlib 0.10.2: the process sat idle in `BlockUntilReady` on its third call).
    **Returns** `(theta, table)`: the coordinates of the grid point of least loss
    (transfer path included) and {"names", "values" (G, n) human, "loss" (G,), "failed"
    (G,)}."""
    import itertools

    th0 = problem.theta0() if theta0 is None else np.asarray(theta0, float)
    names = list(grid)
    axes = [grid_values(problem, n, v) if isinstance(v, (int, np.integer)) else np.asarray(v, float).ravel()
            for n, v in grid.items()]
    for n, a in zip(names, axes):
        p = problem._params[problem.names.index(n)] if n in problem.names else None
        if p is None:
            raise ValueError(f"grid over {n!r}, which is not fitted ({', '.join(problem.names)})")
        if a.size < 1:
            raise ValueError(f"grid over {n!r}: no values")
        p.check(a, f"grid over {n}")
        if p.fit == "logit":
            lo, hi = p._range()
            if np.any(a <= lo) or np.any(a >= hi):
                raise ValueError(f"grid over {n!r}: the values must lie inside its fit range ({lo:g}, {hi:g}) {p.unit}")
    values = np.array(list(itertools.product(*axes)), float)
    T = np.tile(th0[:problem.n_phys], (len(values), 1))
    for k, n in enumerate(names):
        i = problem.names.index(n)
        T[:, i] = [problem._params[i].to_theta(v) for v in values[:, k]]
    full = np.concatenate([th0, np.zeros(max(0, problem.n_sim + problem.n_transfer - len(th0)))])
    losses, thetas, failed = [], [], []
    bar = progress_bar(progress, len(values), "start grid")
    for g in range(len(values)):
        th = full.copy()
        th[:problem.n_phys] = T[g]
        la, f = problem._jit_logamp(jnp.asarray(th))
        la, f = np.asarray(la), bool(f)
        failed.append(f)
        bar.update(1)
        if problem.fit_transfer:
            th[problem.n_sim:] = problem.solve_transfer(la)
        r, _ = problem.residuals_and_jacobian(th, jacobian=False, log_amplitudes=(la, f))
        losses.append(math.inf if f else 0.5 * float(r @ r))
        thetas.append(th)
    bar.close()
    failed = np.array(failed)
    if not np.isfinite(losses).any():
        raise RuntimeError("the simulation fails at every point of the start grid: move the stiffness or damping into "
                           "a stable range")
    best = int(np.argmin(losses))
    return thetas[best], {"names": names, "values": values, "loss": np.array(losses), "failed": failed}


def fit_rig(problem: RigProblem, max_iter: int = 20, tol: float = 1e-4, theta0=None, progress: bool = True,
            start_grid: dict | None = None) -> RigResult:
    """Fit `problem` by Levenberg-Marquardt with variable projection: at every trial point
    of the simulated parameters (registry parameters and load torques) the transfer path
    is the exact linear least-squares solution given them (`RigProblem.solve_transfer`),
    and the steps are taken in the simulated parameters only, on the Jacobian projected
    off the transfer path's columns (Kaufman's approximation). The transfer path then
    costs no simulation tangents and no iterations of its own. Stops when the loss falls
    by less than the fraction `tol` in an iteration, or after `max_iter` iterations.
    `start_grid` {name: points}: start from the best point of that grid (`grid_start`;
    the result's `grid` holds its table)."""
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ValueError(f"max_iter = {max_iter!r}: must be an integer >= 1")
    th = problem.theta0() if theta0 is None else np.asarray(theta0, float)
    table = None
    if start_grid:
        th, table = grid_start(problem, start_grid, th, progress)
    res = _fit_from(problem, th, max_iter, tol, progress)
    res.grid = table
    return res


def _fit_from(problem, th, max_iter, tol, progress):
    n_s = problem.n_sim
    if n_s == 0:
        res, J = problem.residuals_and_jacobian(th)
        return _result(problem, th, res, J, [], 0)

    def evaluate(ts, g_prev, jac):
        th = np.concatenate([ts, g_prev if problem.fit_transfer else np.zeros(0)])
        if problem.fit_transfer:
            la, failed = problem._jit_logamp(jnp.asarray(th))
            if bool(failed):
                return None, None, g_prev
            th[n_s:] = problem.solve_transfer(np.asarray(la), g_prev)
        r, J = problem.residuals_and_jacobian(th, jacobian=jac)
        if jac and not np.all(np.isfinite(J)):  # refused by the caller
            return r, J, th[n_s:]
        if jac and problem.fit_transfer:  # project the simulated columns off the transfer path's
            A, Js = J[:, n_s:], J[:, :n_s]
            J = Js - A @ np.linalg.lstsq(A, Js, rcond=None)[0]
        elif jac:
            J = J[:, :n_s]
        return r, J, th[n_s:]

    ts, g = th[:n_s].copy(), th[n_s:].copy()
    r, J, g = evaluate(ts, g, True)
    if r is None:
        raise RuntimeError("the simulation fails at the start values: move the stiffness or damping into a stable range")
    if not np.all(np.isfinite(J)):
        raise RuntimeError("the Jacobian of the fit is not finite at the start values (a simulation tangent "
                           "overflowed): start nearer to plausible values or hold the parameters concerned")
    cost = 0.5 * float(r @ r)
    history, it, lam = [cost], 0, 1e-2
    bar = progress_bar(progress, max_iter, "calibrate rig")
    for it in range(1, max_iter + 1):
        gr, A = J.T @ r, J.T @ J
        improved = False
        for _ in range(8):
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -gr)
            r_new, _, g_new = evaluate(ts + step, g, False)
            c_new = 0.5 * float(r_new @ r_new) if r_new is not None else math.inf
            if math.isfinite(c_new) and c_new < cost:
                improved = True
                break
            lam *= 4
        if not improved:
            break
        rel = (cost - c_new) / max(cost, 1e-300)
        r_t, J_t, g_t = evaluate(ts + step, g_new, True) if rel >= tol else (None, None, None)
        if rel >= tol and not np.all(np.isfinite(J_t)):
            # the residuals are finite there but a simulation tangent overflowed (a run on the
            # edge of stability or of contact loss): refuse the step and take a shorter one
            lam *= 16
            bar.update(1)
            continue
        ts, g, cost, lam = ts + step, g_new, c_new, max(lam / 3, 1e-7)
        history.append(cost)
        bar.update(1)
        bar.set_postfix(loss=f"{cost:.4g}")
        if rel < tol:
            break
        r, J, g = r_t, J_t, g_t
    bar.close()
    th = np.concatenate([ts, g])
    res, J = problem.residuals_and_jacobian(th)
    return _result(problem, th, res, J, history, it)


def residual_sd_db(problem: RigProblem, residuals_db) -> float:
    """The fit's residual standard deviation (dB) over its detected lines, `sqrt(sum r^2 /
    (N - n))` with n the fitted coordinates, at least the line uncertainty `uncertainty_db`;
    NaN when there are no more detected lines than coordinates."""
    det = ~problem.upper
    n = problem.n_sim + problem.n_transfer
    if det.sum() <= n:
        return math.nan
    r = np.asarray(residuals_db)[det]
    return max(math.sqrt(float(np.sum(r**2)) / (det.sum() - n)), problem.uncertainty_db)


def _result(problem, theta, res, J, history, iterations):
    names = problem.coordinate_names()
    cond, cov = covariance(J, names)
    se_t = np.sqrt(np.maximum(np.diag(cov), 0.0))
    model_db, _ = problem.model_db(theta)
    resid = (model_db - problem.ref_db)
    resid = np.where(problem.upper, np.maximum(resid, 0.0), resid)
    # the standard errors with the lines weighted at the misfit the fit leaves, the
    # priors at their own sd: the line rows of J divided by s / sigma (at least 1)
    s = residual_sd_db(problem, resid)
    scale = s / problem.uncertainty_db if np.isfinite(s) else 1.0
    Js = np.array(J, dtype=float)
    Js[:len(problem.ref_db)] /= scale
    cov_s = covariance(Js, names)[1] if scale > 1.0 else cov
    vals = problem.describe(theta)
    th = jnp.asarray(theta)
    # delta method for the registry parameters and the loads
    n_s = problem.n_sim
    d = np.asarray(jax.jacfwd(problem.physical)(th))
    keys = problem.value_names()

    def physical_se(c):
        cp = d @ c @ d.T if len(keys) else np.zeros((0, 0))
        return dict(zip(keys, np.sqrt(np.maximum(np.diag(cp), 0.0)).tolist()))

    se = physical_se(cov)  # at the stated line uncertainty: what `determined` and `prior_held` judge
    se_scaled = physical_se(cov_s)
    se_t_scaled = np.sqrt(np.maximum(np.diag(cov_s), 0.0))
    determined, prior_held, at_bound = {}, {}, {}
    for i, n in enumerate(problem.names):
        p = problem._params[i]
        determined[n] = bool(se_t[i] < p.determined_se)
        prior_held[n] = bool(n in problem.priors and se[n] > 0.7 * problem.priors[n][1])
        lo, hi = p.fit_range if p.fit == "logit" and p.fit_range is not None else (p.lo, p.hi)
        v = vals[n]
        span = (hi - lo) if (hi is not None and lo is not None) else abs(v)
        at_bound[n] = bool((hi is not None and v >= hi - 1e-3 * abs(hi)) or (lo not in (None, 0) and v <= lo * 1.001)
                           or (lo is not None and v <= lo + 1e-6 * span) or (hi is not None and v >= hi - 1e-6 * span))
    for i, c in enumerate(problem.load_classes):
        k = f"load_nm[{c}]"
        if problem.fit_loads:
            determined[k] = bool(se_t[problem.n_phys + i] < 0.5)
            sd = problem.loads[c][2]
            prior_held[k] = bool(sd is not None and se[k] > 0.7 * sd)
        at_bound[k] = False
    C, K = len(problem.channels), len(problem.transfer.knots)
    g = np.asarray(problem.ln_gains(th))
    if problem.fit_transfer:
        g_se = se_t_scaled[n_s:].reshape(C, K)
    else:
        g_se = np.zeros((C, K))
    loss = 0.5 * float(res @ res)
    msg = (f"{iterations} iterations, loss {loss:.4g}, condition number of J^T J {cond:.3g}; RMS residual of the "
           f"{int((~problem.upper).sum())} detected lines {np.sqrt(np.mean(resid[~problem.upper] ** 2)):.2f} dB")
    if scale > 1.0:
        msg += (f"; standard errors for the residual sd {s:.2f} dB, {scale:.2f}x those for the line uncertainty "
                f"{problem.uncertainty_db:g} dB")
    bad = [n for n, ok in determined.items() if not ok]
    if bad:
        msg += f"; NOT determined by these data: {', '.join(bad)}"
    held = [n for n, h in prior_held.items() if h]
    if held:
        msg += f"; held by their prior rather than the data: {', '.join(held)}"
    if bad:
        warnings.warn(msg, stacklevel=4)
    return RigResult(np.asarray(theta), vals, se_scaled, determined, prior_held, at_bound, DB * g, DB * g_se, resid,
                     10 ** (model_db / 20), loss, iterations, history, cond, msg, covariance=cov, residual_sd_db=s,
                     std_errors_at_uncertainty=se)


def _check_classes(problem: RigProblem, runs):
    missing = sorted({r.load for r in runs} - set(problem.load_classes))
    if missing:
        raise ValueError(f"load classes {missing} were not fitted (fitted: {list(problem.load_classes)}): a prediction "
                         "needs their torque")


def predict(problem: RigProblem, theta, runs) -> np.ndarray:
    """The fitted model's lines for other `runs` (e.g. recordings left out of the fit),
    with the parameters `theta` of the fitted `problem`: the same gearbox parameters, load
    torques per class and transfer paths. **Returns** `(problem over runs, amplitudes)`:
    the `RigProblem` whose targets they are (its `lines`, `upper`, ...), and the model's
    amplitude at each (signal units). A run's load class must be one of `problem`'s."""
    _check_classes(problem, runs)
    other = problem.with_runs(runs, fit_loads=False, fit_transfer=False,
                              load_values=dict(zip(problem.load_classes, np.asarray(problem.load_torques(
                                  jnp.asarray(theta))).tolist())),
                              transfer_values=np.asarray(problem.ln_gains(jnp.asarray(theta))))
    return other, other.amplitudes(np.asarray(theta)[:problem.n_phys])


def prediction_sd_db(problem: RigProblem, result: RigResult, runs) -> tuple:
    """The standard deviation (dB) of the fitted model's prediction of each line of `runs`
    (the targets of `predict`'s problem, in its order), as a regression's prediction
    interval: `s^2 (1 + g C g^T / sigma^2)`, with `g` the derivative of the line's model dB
    over the fitted coordinates (`RigProblem.model_db_jacobian`), `C` the fit's covariance
    (`result.covariance`, for the line uncertainty sigma = `uncertainty_db`) and `s^2` the
    fit's residual variance over its detected lines, `sum r^2 / (N - n)` (n the fitted
    coordinates; at least sigma^2). The residual variance is the misfit the model leaves on
    the lines it was fitted to (model form and measurement alike), carried to every
    predicted line. **Returns** `(s (dB), sd (N,) dB)`."""
    if result.covariance is None:
        raise ValueError("result.covariance is None: a prediction's spread needs the covariance fit_rig returns")
    _check_classes(problem, runs)
    s = residual_sd_db(problem, result.residuals_db)
    if not np.isfinite(s):
        raise ValueError(f"the fit has {int((~problem.upper).sum())} detected lines for "
                         f"{problem.n_sim + problem.n_transfer} coordinates: no residual variance to carry to a "
                         "prediction")
    s2 = s**2
    full = problem.with_runs(runs)
    G = full.model_db_jacobian(result.theta)
    spread = np.einsum("ij,jk,ik->i", G, result.covariance, G) / problem.uncertainty_db ** 2
    return math.sqrt(s2), np.sqrt(s2 * (1.0 + np.maximum(spread, 0.0)))


def naive_prediction(fitted_runs, runs, channels) -> list:
    """The naive predictor of the lines of `runs`: each line's measured amplitude in the
    fitted run of the same load class at the nearest nominal speed (same channel, stage,
    harmonic, sideband), or NaN where there is none. One array per run and channel, in
    the order of `RigProblem`'s targets."""
    out = []
    for r in runs:
        cands = [f for f in fitted_runs if f.load == r.load and f.case == r.case]
        if not cands:
            cands = [f for f in fitted_runs if f.load == r.load]
        best = min(cands, key=lambda f: abs(f.speed_hz - r.speed_hz)) if cands else None
        for ch in channels:
            ref = {} if best is None else {(ln.stage, ln.harmonic, ln.sideband): ln.amplitude for ln in best.lines[ch.name]}
            out.append(np.array([ref.get((ln.stage, ln.harmonic, ln.sideband), np.nan) for ln in r.lines[ch.name]]))
    return out


def holdout_report(problem: RigProblem, result: RigResult, held_runs) -> dict:
    """Prediction of `held_runs` from a fit: per line the measured, predicted and naive
    amplitudes, their dB errors and the prediction's standard deviation
    (`prediction_sd_db`; NaN when the result has no covariance or the fit no more detected
    lines than coordinates); the RMS errors over the detected held-out lines, and the share
    of them within 2 sd of the prediction."""
    other, pred = predict(problem, result.theta, held_runs)
    try:
        s, sd = prediction_sd_db(problem, result, held_runs)
    except ValueError:  # no covariance, or no residual variance to carry
        s, sd = math.nan, np.full(len(pred), math.nan)
    naive = np.concatenate(naive_prediction(problem.runs, held_runs, problem.channels))
    det = ~other.upper
    e_model = DB * np.log(pred / other.amplitude)
    e_naive = DB * np.log(naive / other.amplitude)
    ok = det & np.isfinite(e_naive)
    rows = [{"run": held_runs[other.run_index[k]].label, "channel": problem.channels[other.channel_index[k]].name,
             "stage": ln.stage, "harmonic": ln.harmonic, "sideband": ln.sideband, "frequency_hz": ln.frequency,
             "measured": ln.amplitude, "predicted": float(pred[k]), "naive": float(naive[k]),
             "error_db": float(e_model[k]), "naive_error_db": float(e_naive[k]), "sd_db": float(sd[k]),
             "detected": bool(det[k])}
            for k, ln in enumerate(other.lines)]
    return {"rms_db": float(np.sqrt(np.mean(e_model[ok] ** 2))), "naive_rms_db": float(np.sqrt(np.mean(e_naive[ok] ** 2))),
            "n_lines": int(ok.sum()), "fit_residual_sd_db": s,
            "within_2sd": float(np.mean(np.abs(e_model[det]) <= 2 * sd[det])) if det.any() and np.isfinite(s) else math.nan,
            "lines": rows}


def relative_runs(problem: RigProblem, result: RigResult, fault_runs, healthy_runs) -> list:
    """Runs of a faulty build expressed relative to the healthy fit, for fitting a fault's
    severity with every healthy value held: each line of a fault run becomes the healthy
    model's amplitude of that line times the measured change from the healthy run of the
    same nominal speed and load class, `A_model,healthy * A_fault / A_healthy`. The healthy
    model's own misfit of a line then cancels, and what is fitted is what the fault
    changed. Lines detected (over `detect_ratio` times the floor) in both runs are kept."""
    base = {(r.speed_hz, r.load): r for r in healthy_runs}
    missing = [r.label for r in fault_runs if (r.speed_hz, r.load) not in base]
    if missing:
        raise ValueError(f"no healthy run at the speed and load class of {missing}")
    _, model = predict(problem, result.theta, [base[(r.speed_hz, r.load)] for r in fault_runs])
    it = iter(model)
    out = []
    d = problem.detect_ratio
    for r in fault_runs:
        h = base[(r.speed_hz, r.load)]
        lines = {}
        for ch in problem.channels:
            keep = []
            href = {(ln.stage, ln.harmonic, ln.sideband): ln for ln in h.lines[ch.name]}
            for ln in h.lines[ch.name]:
                next_model = next(it)
                ln_f = next((x for x in r.lines[ch.name] if (x.stage, x.harmonic, x.sideband) ==
                             (ln.stage, ln.harmonic, ln.sideband)), None)
                if ln_f is None or ln_f.amplitude < d * ln_f.floor or ln.amplitude < d * ln.floor:
                    continue
                scale = next_model / href[(ln.stage, ln.harmonic, ln.sideband)].amplitude
                keep.append(dataclasses.replace(ln_f, amplitude=ln_f.amplitude * scale, floor=ln_f.floor * scale,
                                                frequency=ln.frequency))
            lines[ch.name] = tuple(keep)
        out.append(dataclasses.replace(r, speed_rpm=h.speed_rpm, lines=lines))
    return out


def rig_report(problem: RigProblem, result: RigResult) -> dict:
    """JSON layout of a rig fit: parameters, the transfer path, and one row per target."""
    rows = [{"run": problem.runs[problem.run_index[k]].label, "file": problem.runs[problem.run_index[k]].file,
             "channel": problem.channels[problem.channel_index[k]].name, "stage": ln.stage, "harmonic": ln.harmonic,
             "sideband": ln.sideband, "frequency_hz": ln.frequency, "measured": ln.amplitude, "floor": ln.floor,
             "fitted": float(result.model[k]), "residual_db": float(result.residuals_db[k]),
             "upper_bound": bool(problem.upper[k])} for k, ln in enumerate(problem.lines)]
    units = {n: parameters.get(n).unit for n in problem.names}
    at_sigma = result.std_errors_at_uncertainty or {}
    return {"parameters": {n: {"value": v, "std_error": result.std_errors.get(n),
                               "std_error_at_uncertainty": at_sigma.get(n), "determined": result.determined.get(n),
                               "prior_held": result.prior_held.get(n), "at_bound": result.at_bound.get(n),
                               "unit": units.get(n, "N m")} for n, v in result.values.items()},
            "transfer_path": {"knots_hz": problem.transfer.knots.tolist(),
                              "channels": {c.name: {"gain_db": result.transfer_db[i].tolist(),
                                                    "std_error_db": result.transfer_se_db[i].tolist()}
                                           for i, c in enumerate(problem.channels)}},
            "rms_db": result.rms_db(problem), "residual_sd_db": result.residual_sd_db,
            "uncertainty_db": problem.uncertainty_db, "loss": result.loss, "iterations": result.iterations,
            "condition": result.condition, "message": result.message, "targets": rows,
            **({"start_grid": {"names": list(result.grid["names"]), "values": result.grid["values"].tolist(),
                               "loss": [x if math.isfinite(x) else None for x in result.grid["loss"].tolist()]}}
               if result.grid is not None else {})}
