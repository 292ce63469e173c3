"""Contact lines of a helical gear pair with uniform wear (PHYSICS.md section 2; thesis 5.5, 6.1).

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

# 2-point Gauss-Legendre rule on [-1, 1] (exact for cubics; PHYSICS.md 4 asks for 2-3)
GAUSS_X = np.array([-1.0, 1.0]) / np.sqrt(3.0)
GAUSS_W = np.array([1.0, 1.0])


class Segments(NamedTuple):
    """Contact-line segments of the n pairs on a transverse interval [a1, a2].

    `length` (m, along the contact line), `u` (m, transverse position of each Gauss
    point measured from C, shape (n, G)), `weight` (Gauss weights summing to 1, shape (G,)), G = 2.
    """

    length: Float[Array, " n"]
    u: Float[Array, "n G"]
    weight: Float[Array, " G"]


def pair_positions(s, p_bt, n_pairs: int, phase=0.0) -> Float[Array, " n"]:
    """`DL_i = mod(s + (i-1) p_bt + phase, n p_bt)`, i = 1..n, with `s = r_bp theta_p` (m)."""
    i = jnp.arange(n_pairs)
    return jnp.mod(s + i * p_bt + phase, n_pairs * p_bt)


def overlap(s, a1, a2, B):
    """`ov(s; a1, a2) = max(0, min(s - a1, a2 - a1, B, a2 + B - s))` (m, transverse)."""
    return jnp.maximum(0.0, jnp.minimum(jnp.minimum(s - a1, a2 - a1), jnp.minimum(B, a2 + B - s)))


def contact_segments(DL, a1, a2, B, sin_beta_b, b, spur: bool) -> Segments:
    """Segments of each pair's contact line inside the transverse interval [a1, a2].

    Helical: transverse span `lo = max(DL - B, a1)`, `hi = min(DL, a2)`, length
    `(hi - lo)/sin(beta_b)` (zero if empty). Spur (`spur=True`, beta = 0): the contact
    line is the whole face width `b` at `u = DL` when `a1 <= DL < a2`; no division by sin(0).
    """
    w = jnp.asarray(GAUSS_W / 2.0)
    if spur:
        inside = (DL >= a1) & (DL < a2)
        length = jnp.where(inside, b, 0.0)
        u = jnp.broadcast_to(DL[:, None], DL.shape + (GAUSS_X.size,))
        return Segments(length, u, w)
    lo = jnp.maximum(DL - B, a1)
    hi = jnp.minimum(DL, a2)
    span = jnp.maximum(hi - lo, 0.0)
    mid = 0.5 * (lo + hi)
    u = mid[:, None] + 0.5 * span[:, None] * jnp.asarray(GAUSS_X)[None, :]
    return Segments(span / sin_beta_b, u, w)


def contact_line_lengths(DL, geom, wear_depth, spur: bool, b) -> Float[Array, " n"]:
    """Contact-line length of each pair, `L_i = ov(DL_i; delta, L_CD)/sin(beta_b)` (m).

    Thesis Eq 5.22-5.23 and 6.2 in the corrected form of PHYSICS.md section 2.
    """
    return contact_segments(DL, wear_depth, geom.L_CD, geom.B, jnp.sin(geom.beta_b), b, spur).length


def flank_segments(DL, geom, wear_depth, spur: bool, b) -> tuple[Segments, Segments]:
    """Approach (C..P, left of the pitch line) and recess (P..D) segments of every pair.

    With wear deeper than L_CP the approach flank is fully worn: its interval is empty.
    Friction arms at a transverse position u: `rho_p = L_AC + u`, `rho_g = L_AB - L_AC - u`.
    """
    sbb = jnp.sin(geom.beta_b)
    split = jnp.maximum(geom.L_CP, wear_depth)
    left = contact_segments(DL, wear_depth, split, geom.B, sbb, b, spur)
    right = contact_segments(DL, split, geom.L_CD, geom.B, sbb, b, spur)
    return left, right


def mean_contact_length(geom, wear_depth, b, spur: bool):
    """Mean of `L_sum` over a mesh period: `(L_CD - delta)/p_bt * b / cos(beta_b)` (m).

    Each pair sweeps the active interval once per n base pitches; the time average of
    its length is (active length x face-width length) / (n p_bt); summed over n pairs.
    """
    active = geom.L_CD - wear_depth
    return active / geom.p_bt * b / jnp.cos(geom.beta_b) if not spur else active / geom.p_bt * b
