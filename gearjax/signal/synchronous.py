"""Angle-domain analysis: tachometer pulses, angular resampling, time synchronous
averaging (thesis 3.2.2, Eq 3.7) and order spectra.

The shaft angle comes either from a tachometer pulse train (`tach_pulses`,
`angle_from_pulses`: any number of pulses per revolution, speed free to drift) or from
a simulation (`Response.shaft_angle`, see `response_angle`). Given the angle of one
shaft, the angle of any other is that angle times the speed ratio (for the PHM09 box the
idler shaft turns at 16/48 of the input shaft).

Resampling is linear interpolation of the signal at equal angle increments
(`jnp.interp`). Averaged over the sub-sample positions of the new grid, it scales a
component at frequency f by `sinc^2(f/fs)` (normalised sinc): -0.13 % at f = fs/50,
-0.43 % at the third stage-1 mesh harmonic of the PHM09 recordings (2.4 kHz at
66.7 kHz). That is the price of a resampler exact for any speed profile and differentiable.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._validation import is_concrete
from .spectrum import mesh_line_amplitudes, welch_spectrum

TWO_PI = 2.0 * math.pi

#: column of `Response.shaft_angle` for each shaft of the two-stage gearbox
SHAFT_COLUMNS = {"input": 1, "intermediate": 2, "output": 4}


def tach_pulses(tach, fs: float, ppr: int, threshold: float | None = None, name: str = "tachometer"):
    """Times (s) of the rising edges of a tachometer pulse train, to a fraction of a sample.

    **Arguments:** `tach` (n,) the tachometer signal (any units), `fs` its sample rate
    (Hz), `ppr` pulses per revolution, `threshold` the crossing level (default halfway
    between the 1st and 99th percentiles), `name` for error messages.

    Raises `ValueError` when fewer than two revolutions of pulses are found, or when a
    gap between pulses exceeds 1.5 times the median gap (a missed pulse, or a threshold
    that misses some), naming the time of the gap. NumPy (the number of pulses is data-
    dependent), not traced.
    """
    tach = np.asarray(tach, dtype=float)
    if tach.ndim != 1:
        raise ValueError(f"{name}: expected one channel (1-D), got shape {tach.shape}")
    if not isinstance(ppr, (int, np.integer)) or ppr < 1:
        raise ValueError(f"{name}: ppr = {ppr!r} pulses per revolution is not allowed: it must be an integer >= 1")
    if threshold is None:
        lo, hi = np.percentile(tach, [1, 99])
        threshold = 0.5 * (lo + hi)
    below = tach[:-1] < threshold
    i = np.nonzero(below & (tach[1:] >= threshold))[0]
    need = 2 * ppr + 1
    if len(i) < need:
        raise ValueError(f"{name}: found {len(i)} pulses (threshold {threshold:.4g}); at least {need} (two revolutions "
                         f"at ppr = {ppr}) are needed to measure the shaft angle. Check the tachometer channel and ppr")
    frac = (threshold - tach[i]) / (tach[i + 1] - tach[i])
    t = (i + frac) / fs
    gaps = np.diff(t)
    med = np.median(gaps)
    big = np.nonzero(gaps > 1.5 * med)[0]
    if len(big):
        k = big[0]
        raise ValueError(f"{name}: gap of {gaps[k] * 1e3:.4g} ms between pulses at t = {t[k]:.6g} s is "
                         f"{gaps[k] / med:.2f} times the median gap ({len(big)} such gaps): a pulse was missed. "
                         f"Set the threshold explicitly or check ppr")
    return t


def angle_from_pulses(t_pulse, ppr: int, fs: float, n: int):
    """Shaft angle (rad) at the samples covered by the pulses: pulse k is at angle
    `2 pi k / ppr`, and the angle is linear in time between pulses (constant speed
    between pulses, free to drift from one to the next).

    **Returns:** `(angle, start, stop)`: `angle` (stop - start,) for samples
    `start <= i < stop`, the samples between the first and last pulse.
    """
    t_pulse = np.asarray(t_pulse, dtype=float)
    start = int(math.ceil(t_pulse[0] * fs))
    stop = min(int(math.floor(t_pulse[-1] * fs)) + 1, n)
    t = np.arange(start, stop) / fs
    angle = np.interp(t, t_pulse, TWO_PI * np.arange(len(t_pulse)) / ppr)
    return angle, start, stop


def response_angle(response, shaft: str = "input"):
    """Absolute angle (rad) of `shaft` ("input", "intermediate" or "output") in a simulation."""
    if shaft not in SHAFT_COLUMNS:
        raise ValueError(f"shaft = {shaft!r} is not allowed: choose one of {tuple(SHAFT_COLUMNS)}")
    return response.shaft_angle[:, SHAFT_COLUMNS[shaft]]


def revolutions(angle) -> float:
    """Number of whole revolutions covered by `angle` (concrete)."""
    a = np.asarray(angle)
    return int(math.floor((a[-1] - a[0]) / TWO_PI * (1 + 1e-12)))


def default_samples_per_rev(angle) -> int:
    """The power of two at or above the mean number of samples per revolution, so
    resampling loses no bandwidth."""
    a = np.asarray(angle)
    per_rev = len(a) * TWO_PI / (a[-1] - a[0])
    return int(2 ** math.ceil(math.log2(max(per_rev, 8.0))))


def angular_resample(x, angle, samples_per_rev: int, n_rev: int):
    """`x` interpolated at `n_rev * samples_per_rev` equal angle steps from `angle[0]`.

    **Arguments:** `x` (n,) signal, `angle` (n,) increasing shaft angle (rad) at its
    samples, `samples_per_rev`, `n_rev` static integers (`revolutions(angle)` is the
    most the record holds). **Returns:** `(n_rev, samples_per_rev)` array: JAX for a
    traced `x` or `angle` (differentiable), NumPy for concrete ones (the same
    interpolation, without compiling a program per operation and record length).
    """
    xp = np if is_concrete(x, angle) else jnp
    x = xp.asarray(x)
    angle = xp.asarray(angle)
    grid = angle[0] + TWO_PI * xp.arange(n_rev * samples_per_rev) / samples_per_rev
    return xp.interp(grid, angle, x).reshape(n_rev, samples_per_rev)


class Synchronous(NamedTuple):
    """Angle-domain view of a signal: `resampled` (n_rev, samples_per_rev), one row per
    revolution from the starting angle, and `average`, the time synchronous average
    (thesis Eq 3.7), `(samples_per_rev,)`; `angle` (samples_per_rev,) rad from the start."""

    average: jnp.ndarray
    resampled: jnp.ndarray
    angle: jnp.ndarray

    @property
    def n_rev(self) -> int:
        return self.resampled.shape[0]

    @property
    def samples_per_rev(self) -> int:
        return self.resampled.shape[1]


def _check_angle(x, angle):
    a = np.asarray(angle)
    if np.shape(x)[-1] != a.shape[-1]:
        raise ValueError(f"x has {np.shape(x)[-1]} samples but angle has {a.shape[-1]}: they must match")
    if not np.all(np.diff(a) > 0):
        raise ValueError("angle must increase strictly (a shaft turning one way); "
                         f"it decreases or stalls at sample {int(np.argmin(np.diff(a) > 0))}")


def tsa(x, angle, samples_per_rev: int | None = None, n_rev: int | None = None) -> Synchronous:
    """Time synchronous average of `x` over revolutions of the shaft whose angle (rad)
    is `angle` (thesis Eq 3.7, by angular resampling).

    `samples_per_rev` defaults to `default_samples_per_rev(angle)`; `n_rev` to every
    whole revolution in the record. Asynchronous components and noise fall by
    `sqrt(n_rev)` in amplitude. `angle` must be concrete (it fixes shapes); `x` may be
    traced, so `jax.grad` passes through the average.
    """
    _check_angle(x, angle)
    spr = default_samples_per_rev(angle) if samples_per_rev is None else int(samples_per_rev)
    avail = revolutions(angle)
    nr = avail if n_rev is None else int(n_rev)
    if nr < 1 or nr > avail:
        raise ValueError(f"n_rev = {nr} is not allowed: the record holds {avail} whole revolutions of this shaft")
    r = angular_resample(x, angle, spr, nr)
    xp = np if is_concrete(r) else jnp
    return Synchronous(xp.mean(r, axis=0), r, TWO_PI * xp.arange(spr) / spr)


def order_spectrum(x, angle, samples_per_rev: int | None = None, revs_per_segment: int | None = None,
                   overlap: float = 0.5):
    """Amplitude spectrum over shaft orders (cycles per revolution), from the angular
    resampled signal, averaged over segments of `revs_per_segment` revolutions
    (default: all). **Returns:** `(orders, amplitude)`, resolution `1/revs_per_segment`."""
    s = tsa(x, angle, samples_per_rev)
    flat = s.resampled.reshape(-1)
    nper = None if revs_per_segment is None else int(revs_per_segment) * s.samples_per_rev
    return welch_spectrum(flat, s.samples_per_rev, nperseg=nper, overlap=overlap)


def order_lines(x, angle, mesh_order, shaft_order, harmonics=(1, 2, 3), sidebands=(1,),
                samples_per_rev: int | None = None, revs_per_segment: int | None = None, overlap: float = 0.5,
                floor: bool = True):
    """`mesh_line_amplitudes` in the angle domain: lines at `i * mesh_order` and
    `i * mesh_order +- j * shaft_order` (orders of the shaft whose angle is given), read
    from the angular resampled signal, so a speed that drifts during the record does not
    smear them. **Returns:** `MeshLines` with frequencies in orders."""
    s = tsa(x, angle, samples_per_rev)
    flat = s.resampled.reshape(-1)
    nper = None if revs_per_segment is None else int(revs_per_segment) * s.samples_per_rev
    return mesh_line_amplitudes(flat, float(s.samples_per_rev), mesh_order, shaft_order, harmonics, sidebands,
                                nperseg=nper, overlap=overlap, floor=floor)
