"""Tooth faults: breakage of one tooth (thesis 5.11.1) and the wear-roughness relation
(thesis 6.6). Uniform wear itself is `GearStage.wear_depth` / `wear_depth_gear`
(`gearjax.model.contact.active_interval`).

Breakage geometry. The thesis's drawing of its three breakage modes (Fig 5-17) is not in
the text we have; its words are "20 % tooth breakage is where 20 % of the length of the
tooth was removed" (4.6.1) and that the modes reduce the contact stiffness "based on its
shape and severity" (5.11.1). We describe the flank of the broken tooth by two
normalised coordinates: `zeta` in [0, 1] along the face width (tooth length) from the
end where a contact line leads, and `eta` in [0, 1] up the active profile of the broken
tooth (roll length from its lowest contact point to its tip; for the pinion
`eta = u / L_CD`, for the gear `eta = 1 - u / L_CD`, u the transverse position on the
path of contact from its start C). With severity s the removed region is:

- `"rectangular"`: `zeta < s`: the end of the tooth over its full height, s of its length
  (the thesis's experimental fault);
- `"triangular"`: `zeta < s eta`: a corner: s of the length at the tip, tapering to
  nothing at the root (half the area of the rectangular mode);
- `"slice"`: `eta > 1 - s`: a slice off the tip along the whole length, s of the height.

A contact line of a helical pair runs `zeta = (DL - u)/B`, so each region is a half-line
in u and the remaining contact is one interval (`contact.Keep`): the stiffness and the
friction lose exactly the broken part, the severity stays a continuous, differentiable
parameter, and the fault enters once per revolution of the broken gear, when that tooth
is in mesh (tooth sequence: `tooth_in_mesh`).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .. import _validation as V
from .contact import Keep

MODES = ("rectangular", "triangular", "slice")
GEARS = ("pinion", "gear")


class ToothBreakage(eqx.Module):
    """Breakage of one tooth of one gear of a stage.

    **Arguments:** `severity` s in [0, 1) (fraction removed, see the module docstring;
    thesis: 0.2 and 0.4; a float leaf, differentiable); `mode` "rectangular",
    "triangular" or "slice" (static); `gear` "pinion" or "gear" (static); `tooth` index
    of the broken tooth, 0 = the tooth that enters mesh first (static).
    """

    severity: float
    mode: str = eqx.field(static=True, default="rectangular")
    gear: str = eqx.field(static=True, default="pinion")
    tooth: int = eqx.field(static=True, default=0)

    def __check_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"breakage mode = {self.mode!r} is not known; choose one of {MODES}")
        if self.gear not in GEARS:
            raise ValueError(f"breakage gear = {self.gear!r} is not allowed; choose one of {GEARS}")
        if not isinstance(self.tooth, int) or self.tooth < 0:
            raise ValueError(f"breakage tooth = {self.tooth!r} must be an integer >= 0")
        if V.is_concrete(self.severity):
            V.in_range("breakage severity", self.severity, 0.0, 1.0, hi_open=True)


def tooth_in_mesh(s_along, p_bt, n_pairs: int, phase, z: int):
    """Index (0..z-1) of the tooth of a z-tooth gear held by each pair slot.

    Slot i is at `DL_i = mod(P_i, n p_bt)`, `P_i = s + i p_bt + phase`; it takes a new
    tooth each time P_i passes a multiple of `n p_bt`, n teeth after its previous one, and
    teeth enter the mesh one base pitch apart, so the tooth sequence number of slot i is
    `n floor(P_i / (n p_bt)) - i` (teeth counted in order of engagement, from 0)."""
    i = jnp.arange(n_pairs)
    P = s_along + i * p_bt + phase
    seq = n_pairs * jnp.floor(P / (n_pairs * p_bt)) - i
    return jnp.mod(seq, z).astype(jnp.int32)


def breakage_keep(br: ToothBreakage, DL, geom, faulty):
    """`contact.Keep` for the pairs at `DL` (n,), `faulty` (n,) bool marking the pairs
    whose tooth is broken; the others keep everything."""
    s = br.severity
    if not V.is_concrete(s):
        s = V.check((s < 0) | (s >= 1), "breakage severity must be in [0, 1) (fraction of the tooth removed)", s)
    B = jnp.where(geom.B > 0, geom.B, 1.0)  # B = 0 (spur): only the spur fraction is used
    L = geom.L_CD
    pinion = br.gear == "pinion"
    eta = DL / L if pinion else 1.0 - DL / L  # spur contact at u = DL
    if br.mode == "rectangular":
        alpha, beta, frac = DL / B - s, -1.0 / B, 1.0 - s
    elif br.mode == "triangular":
        alpha, beta = (DL / B, -(1.0 / B + s / L)) if pinion else (DL / B - s, -1.0 / B + s / L)
        frac = 1.0 - s * eta
    else:  # slice
        alpha, beta = (1.0 - s, -1.0 / L) if pinion else (-s, 1.0 / L)
        frac = jnp.where(eta <= 1.0 - s, 1.0, 0.0)
    alpha, beta, frac = (jnp.broadcast_to(jnp.asarray(a, dtype=float), DL.shape) for a in (alpha, beta, frac))
    return Keep(jnp.where(faulty, alpha, 1.0), jnp.where(faulty, beta, 0.0), jnp.where(faulty, frac, 1.0))


def effective_roughness(stage, geom):
    """Composite rms roughness S (m) of a worn stage: `S0 (1 + g r_delta)`, r_delta =
    (delta_p + delta_g) / L_CD the wear ratio and g = `stage.roughness_wear_gain`.

    The thesis states that wear roughens the flanks and so raises the EHL friction
    (6.6, Fig 6-4b) but gives no relation; the default g = 10 (S doubles at 10 % wear) is
    an ASSUMED placeholder to calibrate; g = 0 disables it."""
    r = (stage.wear_depth + stage.wear_depth_gear) / geom.L_CD
    return stage.roughness * (1.0 + stage.roughness_wear_gain * r)


def stage_keep(stage, geom, s_along, DL):
    """`Keep` of a stage at pinion arc `s_along` (m), or None when it has no breakage."""
    br = stage.breakage
    if br is None:
        return None
    z = stage.z_p if br.gear == "pinion" else stage.z_g
    faulty = tooth_in_mesh(s_along, geom.p_bt, stage.n_pairs, stage.mesh_phase, z) == (br.tooth % z)
    return breakage_keep(br, DL, geom, faulty)


def mesh_stiffness_curve(stage, n_per_mesh: int = 64, revolutions: float = 1.0):
    """Stiffness over `revolutions` of the broken gear (of the pinion if healthy), at the
    nominal rotation: **returns** `(mesh_periods (N,), pair (N,), total (N,))` with
    `pair` the stiffness k_l L of the pair that holds the broken tooth (tooth 0 of the
    pinion when healthy) and `total` K_t = k_l L_sum (N/m), `n_per_mesh` points per mesh
    period. The thesis plots these (Figs 5-18 to 5-20)."""
    import jax

    from .contact import contact_line_lengths, pair_positions


    g = stage.geometry()
    br = stage.breakage
    gear, tooth = ("pinion", 0) if br is None else (br.gear, br.tooth)
    z = stage.z_p if gear == "pinion" else stage.z_g
    n = int(round(revolutions * z * n_per_mesh))
    s = jnp.arange(n) * g.p_bt / n_per_mesh

    def at(si):
        DL = pair_positions(si, g.p_bt, stage.n_pairs, stage.mesh_phase)
        keep = stage_keep(stage, g, si, DL)
        L = contact_line_lengths(DL, g, stage.wear_depth, stage.spur, stage.b, stage.wear_depth_gear, keep)
        slot = tooth_in_mesh(si, g.p_bt, stage.n_pairs, stage.mesh_phase, z) == (tooth % z)
        return stage.stiffness_density * jnp.sum(jnp.where(slot, L, 0.0)), stage.stiffness_density * jnp.sum(L)

    pair, total = jax.vmap(at)(s)
    return s / g.p_bt, pair, total


def with_wear(gearbox, ratio, stage: int = 1, gear: str = "pinion", tooth_variation: float = 0.0, seed: int = 0):
    """`gearbox` with wear `ratio` = delta / L_CD (thesis Eq 6.1; 0-0.10 in the thesis) on
    the `gear` ("pinion" or "gear") of `stage` (1 or 2). `ratio` may be traced
    (differentiate or vmap over it).

    `tooth_variation` c > 0 makes the depth differ from tooth to tooth: tooth k is worn
    `f_k delta` with lognormal factors f_k of coefficient of variation c and mean exactly 1
    over the teeth (`ratio` stays the mean; `errors.GearErrors.wear_factors`), over a
    standard-normal pattern drawn from `seed`. c may be traced too. c = 0 (default) leaves
    the gear's per-tooth factors as they are (uniform unless set before)."""
    import equinox as eqx

    from .errors import GearErrors, wear_pattern, with_gear_errors

    if V.is_concrete(tooth_variation):
        V.in_range("tooth_variation", tooth_variation, 0.0, 2.0)
    if stage not in (1, 2):
        raise ValueError(f"wear stage = {stage!r} is not allowed: 1 or 2")
    if gear not in GEARS:
        raise ValueError(f"wear gear = {gear!r} is not allowed: choose one of {GEARS}")
    if V.is_concrete(ratio):
        V.in_range("wear ratio", ratio, 0.0, 1.0, hi_open=True)
    st = gearbox.stages[stage - 1]
    L = st.geometry().L_CD
    depth = ratio * L
    other = st.wear_depth_gear if gear == "pinion" else st.wear_depth
    if V.is_concrete(ratio, other) and float(depth) + float(other) >= float(L):
        raise ValueError(f"stage {stage}: pinion and gear wear together ({(float(depth) + float(other)) * 1e6:.4g} um) "
                         f"must be below L_CD = {float(L) * 1e6:.4g} um")
    if not (V.is_concrete(tooth_variation) and float(tooth_variation) == 0.0):
        z = st.z_p if gear == "pinion" else st.z_g
        errs = st.errors_p if gear == "pinion" else st.errors_g
        errs = GearErrors(z=z) if errs is None else errs
        errs = errs.replace(wear_variation=tooth_variation, wear_pattern=wear_pattern(z, seed))
        gearbox = with_gear_errors(gearbox, stage, gear, errs)
        if V.is_concrete(depth, other, tooth_variation):
            deepest = float(jnp.max(errs.wear_factors())) * float(depth)
            if deepest + float(other) >= float(L):
                raise ValueError(f"stage {stage}: the most worn tooth ({deepest * 1e6:.4g} um) and the other gear's wear "
                                 f"must stay below L_CD = {float(L) * 1e6:.4g} um: lower the ratio or the variation")
    if gear == "pinion":
        return eqx.tree_at(lambda g: g.stages[stage - 1].wear_depth, gearbox, depth)
    return eqx.tree_at(lambda g: g.stages[stage - 1].wear_depth_gear, gearbox, depth)


def check_breakage_tooth(breakage: ToothBreakage, z_p: int, z_g: int, name: str = "stage"):
    """Raise unless the broken tooth exists on its gear (0 <= tooth < z): a larger index
    would wrap around to another tooth."""
    z = z_p if breakage.gear == "pinion" else z_g
    if not 0 <= int(breakage.tooth) < z:
        raise ValueError(f"{name}.breakage tooth = {breakage.tooth} is not allowed: the {breakage.gear} has {z} teeth, "
                         f"numbered 0 to {z - 1}")


def with_breakage(gearbox, breakage: ToothBreakage | None, stage: int = 1):
    """`gearbox` with `breakage` on `stage` (1 or 2); None removes it."""
    import equinox as eqx

    if stage not in (1, 2):
        raise ValueError(f"breakage stage = {stage!r} is not allowed: 1 or 2")
    if breakage is not None:
        s = gearbox.stages[stage - 1]
        check_breakage_tooth(breakage, s.z_p, s.z_g, f"stage {stage}")
    return eqx.tree_at(lambda g: g.stages[stage - 1].breakage, gearbox, breakage, is_leaf=lambda x: x is None)


def sideband_shafts(gear: str | None = None, stage: int = 1) -> tuple:
    """Shafts (indices into `Response.shaft_frequency`) whose sidebands to read for each
    stage: the pinion shafts (0, 1), except that a fault on the gear of `stage` modulates
    at that gear's shaft (gear 1 turns with shaft 1, gear 2 with shaft 2)."""
    shafts = [0, 1]
    if gear == "gear":
        shafts[stage - 1] = stage
    return tuple(shafts)


def gearbox_sideband_shafts(gearbox) -> tuple:
    """`sideband_shafts` for the faults of `gearbox`: a tooth breakage on a stage's gear
    moves that stage's sidebands to the gear's shaft."""
    shafts = [0, 1]
    for j, st in enumerate(gearbox.stages):
        if st.breakage is not None and st.breakage.gear == "gear":
            shafts[j] = j + 1
    return tuple(shafts)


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
