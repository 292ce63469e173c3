"""Spectra and mesh-line extraction (thesis 3.2.3, Eqs 3.8-3.12), as pure JAX functions.

Every function here takes a signal `x` (last axis = samples) and a sample rate `fs`, is
differentiable in `x` (and in the line frequencies), and works under `jit` and `vmap`.
The same functions serve the angle domain: pass samples per revolution as `fs` and
orders as frequencies (`gearjax.signal.synchronous.order_lines` does that for you).

Amplitude convention: a sinusoid `A cos(2 pi f t + phi)` reads `A` (peak amplitude, the
units of `x`), whether or not `f` falls on an FFT bin (see `line_amplitude`).

Segment averaging (Welch): `nperseg` samples per segment (default: the whole record, one
segment), `overlap` the fraction shared by consecutive segments. Amplitudes are averaged
in power, `sqrt(mean_k |A_k|^2)`, so a line in white noise of variance `s^2` reads
`sqrt(A^2 + 6 s^2 / nperseg)` on average (the Hann-window noise bandwidth is 1.5 bins).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import _validation as V
from .._programs import cached


def hann(n: int, xp=jnp):
    """Periodic Hann window of length n (`xp`: the array namespace, `jax.numpy` or NumPy)."""
    return 0.5 - 0.5 * xp.cos(2 * xp.pi * xp.arange(n) / n)


def _namespace(*xs):
    # NumPy for concrete values (a recording, a finished simulation): eagerly, each JAX
    # operation is a program of its own, compiled for each record length; traced values
    # keep JAX, so the functions stay differentiable and jittable
    return np if V.is_concrete(*xs) else jnp


def _segmentation(n: int, nperseg, overlap: float) -> tuple[int, int, int]:
    """(nperseg, hop, number of segments) for a record of n samples; validated."""
    if nperseg is None:
        nperseg = n
    if isinstance(nperseg, (float, np.floating)) and float(nperseg).is_integer():
        nperseg = int(nperseg)
    if not isinstance(nperseg, (int, np.integer)) or not 8 <= nperseg <= n:
        raise ValueError(f"nperseg = {nperseg!r} is not allowed: it must be an integer in [8, {n}] "
                         f"(the record has {n} samples)")
    if not 0.0 <= float(overlap) < 1.0:
        raise ValueError(f"overlap = {overlap!r} is not allowed: it must be in [0, 1)")
    hop = max(1, int(round(nperseg * (1.0 - float(overlap)))))
    return int(nperseg), hop, 1 + (n - int(nperseg)) // hop


def frames(x, nperseg=None, overlap: float = 0.5):
    """Overlapping segments of `x`: shape `(..., n_segments, nperseg)`, each with its mean
    removed (NumPy arrays for a concrete `x`, JAX arrays for a traced one)."""
    xp = _namespace(x)
    x = xp.asarray(x)
    L, hop, F = _segmentation(x.shape[-1], nperseg, overlap)
    idx = np.arange(F)[:, None] * hop + np.arange(L)[None, :]
    seg = x[..., idx]
    return seg - xp.mean(seg, axis=-1, keepdims=True)


def welch_spectrum(x, fs, nperseg=None, overlap: float = 0.5):
    """Hann-windowed, segment-averaged one-sided amplitude spectrum.

    **Arguments:** `x` (..., n) signal, `fs` sample rate (Hz), `nperseg` samples per
    segment (default all), `overlap` fraction in [0, 1).

    **Returns:** `(f, amplitude)`: `f` (nperseg//2 + 1,) in Hz, resolution `fs/nperseg`;
    `amplitude` (..., nperseg//2 + 1) in units of `x`, power-averaged over segments.
    A sinusoid of amplitude A on a bin reads A. NumPy arrays for a concrete `x` (one
    program per operation and record length is what JAX would compile eagerly), JAX arrays
    for a traced one.
    """
    xp = _namespace(x, fs)
    seg = frames(x, nperseg, overlap)
    L = seg.shape[-1]
    w = hann(L, xp)
    X = xp.fft.rfft(seg * w, axis=-1)
    amp2 = (2.0 * xp.abs(X) / xp.sum(w)) ** 2
    return xp.fft.rfftfreq(L, 1.0 / fs), xp.sqrt(xp.mean(amp2, axis=-2))


def amplitude_spectrum(x, fs):
    """One-sided Hann-windowed amplitude spectrum of the whole record (one segment):
    a sinusoid of amplitude A on a bin reads A. **Returns:** `(f (Hz), amplitude (units of x))`."""
    return welch_spectrum(x, fs, nperseg=None)


def frame_dtft(x, fs, f, nperseg=None, overlap: float = 0.5):
    """Complex amplitude of each Hann-windowed segment at the exact frequencies `f` (Hz):
    `c_k(f) = 2 sum_n w_n x_k[n] exp(-i 2 pi f n / fs) / sum_n w_n`, phase referred to the
    start of segment k. **Returns:** complex array `(n_segments, *f.shape)` (units of x)."""
    x = jnp.asarray(x)
    if x.ndim != 1:
        raise ValueError(f"x must be one signal (1-D), got shape {x.shape}; use jax.vmap for several")
    seg = frames(x, nperseg, overlap)
    L = seg.shape[-1]
    w = hann(L)
    f = jnp.asarray(f, dtype=float)
    ph = 2 * jnp.pi * f[..., None] * (jnp.arange(L) / fs)
    segw = seg * w
    re = jnp.einsum("kl,...l->k...", segw, jnp.cos(ph))
    im = -jnp.einsum("kl,...l->k...", segw, jnp.sin(ph))
    return (re + 1j * im) * (2.0 / jnp.sum(w))


def line_amplitude(x, fs, f, nperseg=None, overlap: float = 0.5):
    """Amplitude (units of x) of the line at frequency `f` (Hz, any shape).

    The Hann-windowed discrete-time Fourier transform is evaluated *exactly at `f`*
    (not at the nearest FFT bin) in each segment and power-averaged over segments:
    `sqrt(mean_k |c_k(f)|^2)` (see `frame_dtft`). This removes the picket-fence error, so
    a line between bins reads its amplitude to within the leakage of neighbouring
    lines: a Hann window leaks `1/(pi d (d^2 - 1))` of a line `d` bins away (-45 dB at
    4 bins, -70 dB at 10). Differentiable in `x` and `f`.
    """
    c = frame_dtft(x, fs, f, nperseg, overlap)
    p = jnp.mean(c.real**2 + c.imag**2, axis=0)
    return jnp.sqrt(p + 1e-300)


def hann_sidelobe(d):
    """Envelope of the Hann window's leakage, relative to the line itself, at `d` bins from
    a line: `1 / (pi d |d^2 - 1|)` beyond the main lobe (`d >= 2`; it bounds
    `|sin(pi d)| / (pi d |d^2 - 1|)`, the exact leakage, from above and is -32 dB at 2.5
    bins, -45 dB at 4), and 1 inside it (`d < 2`: the two lines are not resolved)."""
    d = np.abs(np.asarray(d, dtype=float))
    with np.errstate(divide="ignore"):
        env = 1.0 / (np.pi * np.maximum(d, 2.0) * np.abs(np.maximum(d, 2.0) ** 2 - 1.0))
    return np.where(d < 2.0, 1.0, env)


def noise_floor(x, fs, f, band, guard_bins: float = 3.0, nperseg=None, overlap: float = 0.5):
    """Noise floor next to the line at `f` (Hz): the median of the segment-averaged
    amplitude spectrum (`welch_spectrum`) over the bins `guard_bins * fs/nperseg <=
    |f_k - f| <= band`, i.e. both sides of the line, outside its Hann main lobe (2 bins).

    A bin holding only Gaussian noise of the same spectrum reads about this value (the
    median of the Rayleigh distribution is 0.83 of its RMS). Strong lines raise it by
    their window leakage (about -60 dB at 7 bins), which bounds the dynamic range the
    floor can show. Not differentiated (a diagnostic). `band` (Hz) broadcasts with `f`.
    **Returns:** array of `f`'s shape (units of x).
    """
    floor, n_in, df = _noise_floor(x, fs, f, band, guard_bins, nperseg, overlap)
    if V.is_concrete(n_in):
        if np.any(np.asarray(n_in) < 2):
            raise ValueError(_floor_message(float(jnp.min(jnp.asarray(band, dtype=float))), float(df)))
    else:
        floor = V.check(n_in < 2, _FLOOR_TRACED, floor)
    return floor


_FLOOR_TRACED = ("noise_floor: fewer than 2 spectral bins beside a line; the resolution fs/nperseg is too coarse: "
                 "use a longer record or a larger nperseg")


def _floor_message(band: float, df: float) -> str:
    return (f"noise_floor: band = {band:.4g} Hz holds fewer than 2 spectral bins outside the line's main lobe at "
            f"resolution fs/nperseg = {df:.4g} Hz: use a longer record or a larger nperseg")


def _noise_floor(x, fs, f, band, guard_bins, nperseg, overlap):
    """`noise_floor` unchecked: `(floor, bins in the band (f's shape), bin width)`."""
    fk, amp = welch_spectrum(x, fs, nperseg, overlap)
    df = fk[1] - fk[0]
    f = jnp.asarray(f, dtype=float)
    band = jnp.broadcast_to(jnp.asarray(band, dtype=float), f.shape)
    d = jnp.abs(fk - f[..., None])
    mask = (d >= guard_bins * df) & (d <= band[..., None])
    n_in = jnp.sum(mask, axis=-1)
    floor = jnp.nanmedian(jnp.where(mask, amp, jnp.nan), axis=-1)
    return jax.lax.stop_gradient(floor), n_in, df


class MeshLines(NamedTuple):
    """Mesh-harmonic and sideband amplitudes of one signal (units of the signal).

    Shapes: `S` stages, `I` harmonics, `J` sideband orders; the last axis of the
    sideband arrays is (lower `i f_m - j f_r`, upper `i f_m + j f_r`). The `*_floor`
    arrays are the noise floor next to each line (`noise_floor`, band `f_r / 2`), NaN-
    free; zero when the floor was not requested. Frequencies in Hz (or orders).
    `sideband_bins` (S, J): how far each sideband order lies from its harmonic, `j f_r`, in
    frequency bins `fs / N` of the analysis window (N samples per segment); the Hann
    window separates two lines only at `RESOLVED_BINS` = 2 bins or more (its main lobe
    is +-2 bins wide), so a sideband closer than that reads the harmonic's leakage."""

    harmonics: jnp.ndarray  # (S, I)
    sidebands: jnp.ndarray  # (S, I, J, 2)
    harmonic_floor: jnp.ndarray  # (S, I)
    sideband_floor: jnp.ndarray  # (S, I, J, 2)
    harmonic_frequency: jnp.ndarray  # (S, I)
    sideband_frequency: jnp.ndarray  # (S, I, J, 2)
    sideband_bins: jnp.ndarray | None = None  # (S, J)


RESOLVED_BINS = 2.0  # half-width of the Hann window's main lobe, in bins


def line_frequencies(mesh_frequency, shaft_frequency, harmonics=(1, 2, 3), sidebands=(1,)):
    """`(f_h (S, I), f_s (S, I, J, 2))`: `i f_m` and `i f_m -+ j f_r` for each stage."""
    fm = jnp.atleast_1d(jnp.asarray(mesh_frequency, dtype=float))
    fr = jnp.atleast_1d(jnp.asarray(shaft_frequency, dtype=float))
    h = jnp.asarray(harmonics, dtype=float)
    s = jnp.asarray(sidebands, dtype=float)
    f_h = fm[:, None] * h[None, :]
    d = fr[:, None, None] * s[None, None, :]
    f_s = jnp.stack([f_h[:, :, None] - d, f_h[:, :, None] + d], axis=-1)
    return f_h, f_s


def mesh_line_amplitudes(x, fs, mesh_frequency, shaft_frequency, harmonics=(1, 2, 3), sidebands=(1,),
                         nperseg=None, overlap: float = 0.5, floor: bool = True) -> MeshLines:
    """Amplitudes of `x` at `i f_m` and `i f_m +- j f_r` (thesis Eqs 3.9-3.12).

    **Arguments:** `x` (n,) signal; `fs` sample rate (Hz); `mesh_frequency` (S,) and
    `shaft_frequency` (S,) the mesh frequency of each stage and the shaft frequency
    whose sidebands to read (Hz; thesis: the pinion shaft of the stage); `harmonics`,
    `sidebands` the integers i and j; `nperseg`, `overlap` segment averaging (module
    docstring); `floor` also estimate the noise floor next to each line.

    Lines are read by `line_amplitude` (exact-frequency DTFT, no picket-fence error).
    Raises `ValueError` (eagerly, or through `eqx.error_if` under jit) when a line lies
    at or above the Nyquist frequency `fs/2` or below 0.
    """
    if V.is_concrete(x, mesh_frequency, shaft_frequency):
        return _mesh_lines_concrete(x, fs, mesh_frequency, shaft_frequency, harmonics, sidebands, nperseg, overlap,
                                    floor)
    x = jnp.asarray(x)
    _, f_s = line_frequencies(mesh_frequency, shaft_frequency, harmonics, sidebands)
    top = jnp.max(f_s)
    if V.is_concrete(top, f_s):
        _check_line_frequencies(np.asarray(f_s), fs, harmonics, sidebands)
    else:
        x = V.check((top >= fs / 2) | (jnp.min(f_s) < 0),
                    f"a requested mesh line lies outside [0, fs/2 = {fs / 2:.6g} Hz): fewer harmonics, or sample faster",
                    x)
    lines, n_in, df = _mesh_lines_values(x, mesh_frequency, shaft_frequency, fs, harmonics, sidebands, nperseg,
                                         overlap, floor)
    if not floor:
        return lines
    if V.is_concrete(n_in):
        if int(n_in) < 2:
            raise ValueError(_floor_message(float(0.5 * jnp.min(jnp.atleast_1d(shaft_frequency))), float(df)))
        return lines
    hf, sf = V.check(n_in < 2, _FLOOR_TRACED, (lines.harmonic_floor, lines.sideband_floor))
    return lines._replace(harmonic_floor=hf, sideband_floor=sf)


def _check_line_frequencies(f_s, fs, harmonics, sidebands):
    top = float(np.max(f_s))
    if top >= fs / 2:
        raise ValueError(f"fs = {fs:.6g} Hz cannot resolve the requested lines: the highest, "
                         f"{top:.6g} Hz (harmonic {max(harmonics)} plus sideband {max(sidebands)}), "
                         f"is at or above fs/2 = {fs / 2:.6g} Hz; ask for fewer harmonics or sample faster")
    if float(np.min(f_s)) < 0:
        raise ValueError(f"a lower sideband falls below 0 Hz ({float(np.min(f_s)):.4g} Hz): ask for fewer sideband "
                         f"orders than f_m / f_r")


def _mesh_lines_values(x, mesh_frequency, shaft_frequency, fs, harmonics, sidebands, nperseg, overlap, floor):
    """The arithmetic of `mesh_line_amplitudes`, unchecked: `(MeshLines, fewest bins beside a
    line, bin width)`."""
    f_h, f_s = line_frequencies(mesh_frequency, shaft_frequency, harmonics, sidebands)
    harm = line_amplitude(x, fs, f_h, nperseg, overlap)
    side = line_amplitude(x, fs, f_s, nperseg, overlap)
    fr = jnp.atleast_1d(jnp.asarray(shaft_frequency, dtype=float))
    if floor:
        hf, n_h, df = _noise_floor(x, fs, f_h, 0.5 * fr[:, None], 3.0, nperseg, overlap)
        sf, n_s, _ = _noise_floor(x, fs, f_s, 0.5 * fr[:, None, None, None], 3.0, nperseg, overlap)
        n_in = jnp.minimum(jnp.min(n_h), jnp.min(n_s))
    else:
        hf, sf = jnp.zeros_like(harm), jnp.zeros_like(side)
        n_in, df = jnp.asarray(2), jnp.asarray(fs / x.shape[-1])
    n_win = x.shape[-1] if nperseg is None else nperseg
    bins = fr[:, None] * jnp.asarray(sidebands, dtype=float)[None, :] * (n_win / fs)
    return MeshLines(harm, side, hf, sf, f_h, f_s, bins), n_in, df


_mesh_lines_jit = jax.jit(_mesh_lines_values, static_argnames=("fs", "harmonics", "sidebands", "nperseg", "overlap",
                                                               "floor"))
_mesh_lines_cached = cached(_mesh_lines_jit)


def _mesh_lines_concrete(x, fs, mesh_frequency, shaft_frequency, harmonics, sidebands, nperseg, overlap, floor):
    # a recording or a finished simulation: one compiled program (kept in the program
    # cache, `gearjax._programs`, with the compilation cache on) instead of about a hundred
    # eager operations, each lowered and compiled on its own; the checks read its results
    x = np.asarray(x)  # NumPy: eager JAX conversions would each compile a small program
    fm = np.atleast_1d(np.asarray(mesh_frequency, dtype=float))
    fr = np.atleast_1d(np.asarray(shaft_frequency, dtype=float))
    harmonics, sidebands = tuple(np.asarray(harmonics).tolist()), tuple(np.asarray(sidebands).tolist())
    _segmentation(x.shape[-1], nperseg, overlap)  # its errors, before the program is traced
    lines, n_in, df = _mesh_lines_cached(x, fm, fr, fs=float(fs), harmonics=harmonics, sidebands=sidebands,
                                         nperseg=None if nperseg is None else int(nperseg), overlap=float(overlap),
                                         floor=bool(floor))
    _check_line_frequencies(np.asarray(lines.sideband_frequency), fs, harmonics, sidebands)
    if floor and int(n_in) < 2:
        raise ValueError(_floor_message(float(0.5 * np.min(np.asarray(fr))), float(df)))
    return lines


def mesh_lines(response, harmonics=(1, 2, 3), sidebands=(1,), signal=None, nperseg=None, overlap: float = 0.5,
               floor: bool = False, sideband_shafts=(0, 1)) -> MeshLines:
    """`mesh_line_amplitudes` of a simulation: the signal is `signal` (default
    `response.sensor`), the lines those of `response.mesh_frequency`, with sidebands of
    the shafts `sideband_shafts` (indices into `response.shaft_frequency`: 0 input,
    1 intermediate, 2 output; default each stage's pinion shaft, (0, 1); a fault on gear 1
    modulates at shaft 1, on gear 2 at shaft 2)."""
    x = response.sensor if signal is None else signal
    xp = np if V.is_concrete(response.shaft_frequency) else jnp  # NumPy: no eager programs
    fr = xp.stack([xp.asarray(response.shaft_frequency)[k] for k in sideband_shafts])
    return mesh_line_amplitudes(x, response.fs, response.mesh_frequency, fr, harmonics, sidebands, nperseg, overlap,
                                floor)


def rms(x):
    """Root mean square about the mean (thesis Eqs 3.1-3.2), over the last axis."""
    x = jnp.asarray(x)
    return jnp.sqrt(jnp.mean((x - jnp.mean(x, axis=-1, keepdims=True)) ** 2, axis=-1))


def peak(x):
    """Peak level `max |x|` (thesis Eq 3.4), over the last axis."""
    return jnp.max(jnp.abs(jnp.asarray(x)), axis=-1)


def crest_factor(x):
    """Crest factor, peak level / RMS of the same signal (thesis Eq 3.3), over the last
    axis. Both are taken about the mean, as `rms` is: `max |x - mean| / rms(x)`, so an
    offset does not change it; a sinusoid gives sqrt(2) with or without one. (`peak` is
    the level about zero.)"""
    x = jnp.asarray(x)
    return peak(x - jnp.mean(x, axis=-1, keepdims=True)) / rms(x)


def kurtosis(x):
    """Kurtosis, the normalised fourth central moment (thesis Eq 3.5; Gaussian noise
    gives 3, a sinusoid 1.5), over the last axis."""
    x = jnp.asarray(x)
    d = x - jnp.mean(x, axis=-1, keepdims=True)
    return jnp.mean(d**4, axis=-1) / jnp.mean(d**2, axis=-1) ** 2
