"""Contact lines of a helical gear pair with uniform wear (docs/model/contact.md; thesis 5.5, 6.1).

A tooth pair i sits at transverse position `DL_i` along the path of contact (measured
from the start of contact C). Its contact line is inclined at the base helix angle and
covers the transverse interval `[DL_i - B, DL_i]`, `B = b tan(beta_b)`, clipped to the
active zone `[delta, L_CD]` (uniform wear depth delta removes the first delta of the
active path, thesis Eq 6.1-6.2). The closed form below holds for both thesis cases
(B > L_CD and B < L_CD); thesis Eq 5.23 is garbled in print.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._math import maximum as _max
from ._math import minimum as _min


def gauss_rule(n: int):
    """n-point Gauss-Legendre nodes on [-1, 1] and weights summing to 1 (NumPy constants)."""
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n_gauss = {n!r} is not allowed: it must be an integer >= 1")
    x, w = np.polynomial.legendre.leggauss(int(n))
    return x, w / 2.0


class Keep(NamedTuple):
    """The part of each pair's contact line that still has material (tooth breakage,
    `gearjax.model.faults`): helical pairs keep the transverse positions u with
    `alpha + beta u >= 0` (a half-line, so the kept part of a segment is one interval);
    spur pairs keep the fraction `spur_fraction` of the face width. Shapes (n,)."""

    alpha: Float[Array, " n"]
    beta: Float[Array, " n"]
    spur_fraction: Float[Array, " n"]


class Segments(NamedTuple):
    """Contact-line segments of the n pairs on a transverse interval [a1, a2].

    `length` (m, along the contact line), `u` (m, transverse position of each Gauss
    point measured from C, shape (n, G)), `weight` (Gauss weights summing to 1, shape (G,)),
    G the number of Gauss points per segment; `mid` and `half` (m, shape (n,)): the
    transverse midpoint and half-span of each segment, `u = mid + half x_g` with the
    Gauss nodes x_g on [-1, 1] (`gauss_rule`).
    """

    length: Float[Array, " n"]
    u: Float[Array, "n G"]
    weight: Float[Array, " G"]
    mid: Float[Array, " n"] | None = None
    half: Float[Array, " n"] | None = None


def pair_positions(s, p_bt, n_pairs: int, phase=0.0) -> Float[Array, " n"]:
    """`DL_i = mod(s + (i-1) p_bt + phase, n p_bt)`, i = 1..n, with `s = r_bp theta_p` (m)."""
    i = jnp.arange(n_pairs)
    return jnp.mod(s + i * p_bt + phase, n_pairs * p_bt)


def contact_segments(DL, a1, a2, B, sin_beta_b, b, spur: bool, keep: Keep | None = None, n_gauss: int = 2
                     ) -> Segments:
    """Segments of each pair's contact line inside the transverse interval [a1, a2].

    Helical: transverse span `lo = max(DL - B, a1)`, `hi = min(DL, a2)`, length
    `(hi - lo)/sin(beta_b)` (zero if empty). Spur (`spur=True`, beta = 0): the contact
    line is the whole face width `b` at `u = DL` when `a1 <= DL < a2`; no division by sin(0).
    A helical pair whose B is 0 (a helix angle traced to 0) gets the spur line too.
    `keep` removes the broken part of a tooth (see `Keep`); `n_gauss` points per segment.

    All array arguments broadcast against each other (shape S, e.g. pairs (n,) or pairs
    x flanks (n, 2)); `length` has shape S and `u` shape S + (G,).
    """
    gx, gw = gauss_rule(n_gauss)
    w = jnp.asarray(gw)
    if spur:
        inside = (DL >= a1) & (DL < a2)
        length = jnp.where(inside, b, 0.0)
        if keep is not None:
            length = length * keep.spur_fraction
        mid = jnp.broadcast_to(jnp.asarray(DL), jnp.shape(length))
        u = jnp.broadcast_to(mid[..., None], jnp.shape(length) + (gx.size,))
        return Segments(length, u, w, mid, jnp.zeros_like(mid))
    # max / min as selects: the derivative of jnp.maximum splits ties evenly through a
    # division, a kernel of its own under jax.jacfwd on XLA:CPU (benchmarks/README.md)
    lo = _max(DL - B, a1)
    hi = _min(DL, a2)
    if keep is not None:
        u0 = -keep.alpha / jnp.where(keep.beta == 0, 1.0, keep.beta)
        lo = jnp.where(keep.beta > 0, _max(lo, u0), lo)
        hi = jnp.where(keep.beta < 0, _min(hi, u0), hi)
        hi = jnp.where((keep.beta == 0) & (keep.alpha < 0), lo, hi)
    span = _max(hi - lo, 0.0)
    mid = 0.5 * (lo + hi)
    half = 0.5 * span
    u = mid[..., None] + half[..., None] * jnp.asarray(gx)
    # a helix angle that reaches 0 as a traced value (tree_at, vmap, grad) leaves B = 0 and
    # sin(beta_b) = 0: there the line is the spur line, the face width at u = DL (its limit
    # as beta -> 0), not 0/0; the safe divisor keeps the derivative finite
    flat = B <= 0.0
    spur_length = jnp.where((DL >= a1) & (DL < a2), b, 0.0)
    if keep is not None:
        spur_length = spur_length * keep.spur_fraction
    length = jnp.where(flat, spur_length, span / jnp.where(flat, 1.0, sin_beta_b))
    return Segments(length, u, w, mid, half)


def active_interval(geom, wear_depth, wear_depth_gear=0.0):
    """Transverse interval of the path of contact that still carries load, `[delta_p,
    L_CD - delta_g]` (m). Uniform wear of the pinion removes the first delta_p of the path
    (its dedendum meets the gear tip there, thesis Eq 6.1-6.2); wear of the gear removes
    the last delta_g (the gear's dedendum meets the pinion tip at the end of the path)."""
    return wear_depth, geom.L_CD - wear_depth_gear


def contact_line_lengths(DL, geom, wear_depth, spur: bool, b, wear_depth_gear=0.0, keep: Keep | None = None
                         ) -> Float[Array, " n"]:
    """Contact-line length of each pair, `L_i = ov(DL_i; delta, L_CD)/sin(beta_b)` (m).

    Thesis Eq 5.22-5.23 and 6.2 in the corrected form of docs/model/contact.md, with the
    active interval of `active_interval` and the broken part removed by `keep`.
    """
    a1, a2 = active_interval(geom, wear_depth, wear_depth_gear)
    return contact_segments(DL, a1, a2, geom.B, jnp.sin(geom.beta_b), b, spur, keep).length


def flank_segments(DL, geom, wear_depth, spur: bool, b, wear_depth_gear=0.0, keep: Keep | None = None,
                   n_gauss: int = 2) -> tuple[Segments, Segments]:
    """Approach (C..P, left of the pitch line) and recess (P..D) segments of every pair.

    With wear deeper than L_CP the approach flank is fully worn: its interval is empty
    (likewise the recess flank for gear wear beyond L_PD).
    Friction arms at a transverse position u: `rho_p = L_AC + u`, `rho_g = L_AB - L_AC - u`.
    """
    sbb = jnp.sin(geom.beta_b)
    a1, a2 = active_interval(geom, wear_depth, wear_depth_gear)
    split = jnp.clip(geom.L_CP, a1, a2)
    left = contact_segments(DL, a1, split, geom.B, sbb, b, spur, keep, n_gauss)
    right = contact_segments(DL, split, a2, geom.B, sbb, b, spur, keep, n_gauss)
    return left, right


def mean_contact_length(geom, wear_depth, b, spur: bool, wear_depth_gear=0.0):
    """Mean of `L_sum` over a mesh period: `(L_CD - delta_p - delta_g)/p_bt * b / cos(beta_b)` (m).

    Each pair sweeps the active interval once per n base pitches; the time average of
    its length is (active length x face-width length) / (n p_bt); summed over n pairs.
    (A broken tooth lowers the mean over a revolution by at most 1/z; not included.)
    """
    active = geom.L_CD - wear_depth - wear_depth_gear
    return active / geom.p_bt * b / jnp.cos(geom.beta_b) if not spur else active / geom.p_bt * b
