"""Higher-order spectra (thesis 3.2.4.2): the conventional bispectrum and bicoherence
(Eqs 3.26, 3.30) and the modulation signal bispectrum (MSB) and its coherence
(Eqs 3.31-3.35), estimated by averaging over Hann-windowed segments with overlap
(70 % overlap; the thesis averages about 90 segments; docs/model/signals.md).

Spectral coefficients are amplitude-scaled (`gearjax.signal.spectrum.frame_dtft`: a sinusoid
of amplitude A has |X| = A), so |B| has units of x^3 and |B_MS| units of x^4.

MSB coherence. The thesis prints Eq 3.35 with the denominator
`E[|X(f2) X(f2) X*(f2) X*(f2)|^2] E[|X(f2+f1) X(f2-f1)|^2]`, which is not dimensionally
consistent with `|B_MS|^2` (x^12 against x^8) and is not bounded by 1. We implement
`b_MS^2 = |B_MS|^2 / (E[|X(f2) X(f2)|^2] E[|X(f2+f1) X(f2-f1)|^2])`: the normalisation
that the Cauchy-Schwarz inequality bounds by 1, equal to 1 for perfectly phase-coupled
modulation, and what the thesis's text says the coherence should do. (We read the
extra `X*(f2) X*(f2)` and square as a typesetting error; the papers the thesis cites
for the MSB could not be consulted here.) The same inequality bounds the bicoherence
of Eq 3.30.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .spectrum import frame_dtft, frames, hann


def _segment_spectra(x, nperseg: int, overlap: float):
    seg = frames(x, nperseg, overlap)
    w = hann(nperseg)
    return jnp.fft.rfft(seg * w, axis=-1) * (2.0 / jnp.sum(w))


def _ratio(num, den):
    """num / den with 0 where den is 0 (a bin with no energy has no coupling)."""
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


class Bispectrum(NamedTuple):
    """`B[i, j]` at `(f1, f2) = (f[i], f[j])` (complex, units x^3) and the squared
    bicoherence `b2[i, j]` in [0, 1]; entries with `f1 + f2` beyond the computed range are 0."""

    f: jnp.ndarray
    B: jnp.ndarray
    b2: jnp.ndarray


def bispectrum(x, fs: float, nperseg: int = 512, overlap: float = 0.7, n_freq: int | None = None) -> Bispectrum:
    """Conventional bispectrum `B(f1, f2) = E[X(f1) X(f2) X*(f1 + f2)]` (Eq 3.26) and
    squared bicoherence `|B|^2 / (E[|X(f1) X(f2)|^2] E[|X(f1 + f2)|^2])` (Eq 3.30).

    **Arguments:** `x` (n,) signal, `fs` (Hz), `nperseg` samples per Hann segment,
    `overlap` in [0, 1), `n_freq` number of bins of each axis (default `nperseg//4 + 1`,
    i.e. up to fs/4, the most for which `f1 + f2` stays below Nyquist).
    Averages over segments with `lax.scan`, so memory is `O(n_freq^2)`.
    """
    X = _segment_spectra(x, nperseg, overlap)
    K = X.shape[-1]
    M = nperseg // 4 + 1 if n_freq is None else int(n_freq)
    if not 2 <= M <= K:
        raise ValueError(f"n_freq = {M} is not allowed: it must be in [2, {K}] for nperseg = {nperseg}")
    i = jnp.arange(M)
    s = i[:, None] + i[None, :]
    valid = s < K
    s = jnp.where(valid, s, 0)

    def step(acc, Xk):
        a, b = Xk[:M], Xk[s]
        prod = a[:, None] * a[None, :]
        return (acc[0] + prod * jnp.conj(b), acc[1] + jnp.abs(prod) ** 2, acc[2] + jnp.abs(b) ** 2), None

    z = jnp.zeros((M, M))
    (B, P12, P3), _ = jax.lax.scan(step, (z.astype(complex), z, z), X)
    F = X.shape[0]
    B, P12, P3 = B / F, P12 / F, P3 / F
    B = jnp.where(valid, B, 0.0)
    b2 = jnp.where(valid, _ratio(jnp.abs(B) ** 2, P12 * P3), 0.0)
    return Bispectrum(jnp.arange(M) * fs / nperseg, B, b2)


class ModulationBispectrum(NamedTuple):
    """`B[i, j]` at modulating frequency `f1 = f_mod[i]` and carrier `f2 = f_carrier[j]`
    (complex, units x^4) and the squared MSB coherence `b2[i, j]` in [0, 1]; entries with
    `f2 - f1 < 0` or `f2 + f1` beyond Nyquist are 0."""

    f_mod: jnp.ndarray
    f_carrier: jnp.ndarray
    B: jnp.ndarray
    b2: jnp.ndarray


def _msb(Xp, Xm, Xc):
    """MSB and coherence from per-segment coefficients at f2+f1, f2-f1 and f2 (axis 0 = segments)."""
    side = Xp * Xm
    car = Xc * Xc
    B = jnp.mean(side * jnp.conj(car), axis=0)
    den = jnp.mean(jnp.abs(car) ** 2, axis=0) * jnp.mean(jnp.abs(side) ** 2, axis=0)
    return B, _ratio(jnp.abs(B) ** 2, den)


def modulation_bispectrum(x, fs: float, nperseg: int = 512, overlap: float = 0.7, n_mod: int | None = None,
                          n_carrier: int | None = None) -> ModulationBispectrum:
    """Modulation signal bispectrum `B_MS(f1, f2) = E[X(f2 + f1) X(f2 - f1) X*(f2) X*(f2)]`
    (Eq 3.31) and its coherence (Eq 3.35, normalisation in the module docstring), on the
    FFT bins of `nperseg`-sample Hann segments.

    `f1` (modulation) runs over the first `n_mod` bins (default `nperseg//8 + 1`), `f2`
    (carrier) over the first `n_carrier` bins (default all, `nperseg//2 + 1`). Memory
    is `O(n_segments * n_mod * n_carrier)`.
    """
    X = _segment_spectra(x, nperseg, overlap)
    K = X.shape[-1]
    Mm = nperseg // 8 + 1 if n_mod is None else int(n_mod)
    Mc = K if n_carrier is None else int(n_carrier)
    if not (1 <= Mm <= K and 1 <= Mc <= K):
        raise ValueError(f"n_mod = {Mm}, n_carrier = {Mc} are not allowed: each must be in [1, {K}]")
    m = jnp.arange(Mm)[:, None]
    c = jnp.arange(Mc)[None, :]
    valid = (c - m >= 0) & (c + m < K)
    ip = jnp.where(valid, c + m, 0)
    im = jnp.where(valid, c - m, 0)
    B, b2 = _msb(X[:, ip], X[:, im], X[:, jnp.broadcast_to(c, ip.shape)])
    return ModulationBispectrum(jnp.arange(Mm) * fs / nperseg, jnp.arange(Mc) * fs / nperseg,
                                jnp.where(valid, B, 0.0), jnp.where(valid, b2, 0.0))


def msb_slice(x, fs: float, f_carrier, f_mod, nperseg: int, overlap: float = 0.7):
    """MSB and its coherence at one carrier (e.g. a mesh harmonic) over modulating
    frequencies (e.g. shaft frequencies and their harmonics), the view the thesis uses
    (Chapters 7-8). Coefficients are evaluated at the exact frequencies `f_carrier` and
    `f_carrier +- f_mod` in each Hann segment (`frame_dtft`), so neither needs to fall on
    a bin. **Returns:** `(B (len f_mod,) complex, units x^4; b2 (len f_mod,) in [0, 1])`.
    """
    f_mod = jnp.atleast_1d(jnp.asarray(f_mod, dtype=float))
    fc = jnp.asarray(f_carrier, dtype=float)
    f = jnp.concatenate([fc + f_mod, fc - f_mod, fc[None]])
    C = frame_dtft(x, fs, f, nperseg, overlap)
    n = f_mod.shape[0]
    return _msb(C[:, :n], C[:, n:2 * n], C[:, 2 * n:])
