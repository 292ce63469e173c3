"""Fault sweeps: simulate a gearbox over a range of wear or breakage severities in one
compiled, vmapped call and read the mesh lines (thesis 5.11 and 6.8-6.9).

Each sweep traces the simulation once (the severity is a traced leaf) and runs all
severities as one batch, so a sweep costs one compilation however many points it has.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .faults import ToothBreakage, sideband_shafts, with_breakage, with_wear
from .simulate import simulate
from .spectrum import mesh_lines


def _lines(gb, op, duration, settle, dt, harmonics, sideband_shafts):
    r = simulate(gb, op, duration=duration, settle=settle, dt=dt)
    return mesh_lines(r, harmonics=harmonics, sidebands=(1,), sideband_shafts=sideband_shafts)


def wear_sweep(gearbox, op, ratios, stage: int = 1, gear: str = "pinion", duration: float = 1.0,
               settle: float = 0.3, dt: float = 5e-6, harmonics=(1, 2, 3)):
    """Mesh lines (`MeshLines`, leading axis = `ratios`) for uniform wear `ratios`
    (delta / L_CD) on `gear` of `stage`; sidebands at each stage's pinion shaft (uniform
    wear is the same on every tooth, so it has no shaft-order signature of its own)."""
    ratios = jnp.asarray(ratios, dtype=float)

    @eqx.filter_jit
    def run(rs):
        return jax.vmap(lambda r: _lines(with_wear(gearbox, r, stage, gear), op, duration, settle, dt, harmonics,
                                         (0, 1)))(rs)

    return run(ratios)


def breakage_sweep(gearbox, op, severities, mode: str = "rectangular", stage: int = 1, gear: str = "pinion",
                   tooth: int = 0, duration: float = 1.0, settle: float = 0.3, dt: float = 5e-6, harmonics=(1, 2, 3)):
    """Mesh lines (leading axis = `severities`) with one broken tooth (`ToothBreakage`)
    on `gear` of `stage`; the sidebands of the broken stage are read at the broken gear's
    shaft (once-per-revolution modulation), the other stage's at its pinion shaft."""
    sev = jnp.asarray(severities, dtype=float)
    shafts = sideband_shafts(gear, stage)

    @eqx.filter_jit
    def run(ss):
        return jax.vmap(lambda s: _lines(with_breakage(gearbox, ToothBreakage(s, mode, gear, tooth), stage), op,
                                         duration, settle, dt, harmonics, shafts))(ss)

    return run(sev)


def stiffness_harmonic(stage, h: int, wear_ratio=0.0):
    """Analytic amplitude of the h-th mesh harmonic of `L_sum(t)` (and so of the mesh
    stiffness) relative to its mean, for uniform wear ratio r (helical, no breakage):
    `2 |sinc(h (1 - r) eps_a) sinc(h eps_b)|` (normalised sinc). The contact-line length
    of a pair is the convolution of a window of the active length `(1 - r) L_CD` with one
    of `B`, and the pairs repeat every base pitch. It explains which mesh harmonics wear
    raises and which it lowers (agrees with the sampled `faults.mesh_stiffness_curve` to
    1e-4 relative; test_faults)."""
    g = stage.geometry()
    return 2.0 * jnp.abs(jnp.sinc(h * (1.0 - wear_ratio) * g.eps_a) * jnp.sinc(h * g.eps_b))
