"""Minimal spectra: a windowed amplitude spectrum and mesh-line amplitudes.

The full condition-monitoring toolbox (Welch averaging, TSA, bispectra) is its own
module; this is what `simulate` and the CLI need.
"""

from __future__ import annotations

import jax.numpy as jnp


def hann(n: int):
    """Periodic Hann window of length n."""
    return 0.5 - 0.5 * jnp.cos(2 * jnp.pi * jnp.arange(n) / n)


def amplitude_spectrum(x, fs: float):
    """One-sided Hann-windowed amplitude spectrum, amplitude-correct: a sinusoid of
    amplitude A on a bin reads A. **Returns:** `(f (Hz), amplitude (units of x))`."""
    x = jnp.asarray(x)
    n = x.shape[-1]
    w = hann(n)
    X = jnp.fft.rfft((x - jnp.mean(x, axis=-1, keepdims=True)) * w, axis=-1)
    amp = 2.0 * jnp.abs(X) / jnp.sum(w)
    return jnp.fft.rfftfreq(n, 1.0 / fs), amp


def line_amplitude(x, fs: float, f):
    """Amplitude (units of x) of the line at frequency `f` (Hz): the Hann-windowed
    discrete-time Fourier transform evaluated exactly at `f`, `2 |sum w x e^{-i 2 pi f t}| / sum w`.

    Evaluating at the line frequency instead of the nearest FFT bin removes the
    picket-fence error, so a line between bins still reads its amplitude (to within the
    leakage of neighbouring lines, which the Hann window keeps below -31 dB at 2 bins),
    and the result is differentiable in both `x` and `f`. `f` may be an array.
    """
    x = jnp.asarray(x)
    n = x.shape[-1]
    w = hann(n)
    t = jnp.arange(n) / fs
    f = jnp.asarray(f)
    ph = 2 * jnp.pi * f[..., None] * t
    xw = (x - jnp.mean(x)) * w
    re = jnp.sum(xw * jnp.cos(ph), axis=-1)
    im = jnp.sum(xw * jnp.sin(ph), axis=-1)
    return 2.0 * jnp.sqrt(re**2 + im**2 + 1e-300) / jnp.sum(w)


def mesh_lines(response, harmonics=(1, 2, 3), sidebands=(1,), signal=None):
    """Amplitudes of `signal` (default `response.sensor`) at `i f_m` and `i f_m +- j f_r`
    for each stage, f_r the stage's pinion shaft frequency.

    **Returns:** `(harm, side)` with `harm[stage, i]` and `side[stage, i, j, 0/1]`
    (lower / upper) as JAX arrays, `stage` in (0, 1).
    """
    x = response.sensor if signal is None else signal
    fm = response.mesh_frequency
    fr = response.shaft_frequency[:2]
    h = jnp.asarray(harmonics, dtype=float)
    s = jnp.asarray(sidebands, dtype=float)
    f_h = fm[:, None] * h[None, :]
    f_lo = f_h[:, :, None] - fr[:, None, None] * s[None, None, :]
    f_hi = f_h[:, :, None] + fr[:, None, None] * s[None, None, :]
    harm = line_amplitude(x, response.fs, f_h)
    side = jnp.stack([line_amplitude(x, response.fs, f_lo), line_amplitude(x, response.fs, f_hi)], axis=-1)
    return harm, side
