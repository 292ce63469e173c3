"""The 18-DOF equations of motion (docs/model/dynamics.md; thesis Eqs 5.57-5.74 corrected).

State (37 values): `q` (18 DOF, rotations relative to the nominal rotation
`phi_k = theta_k - Omega_k t` then translations x, y, z of p1, g1, p2, g2), `v = dq/dt`
(18) and the integral of the motor speed error (1). Rotations relative to the nominal
rotation keep micrometre deflections resolvable in float64 after long runs.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._math import maximum as _max
from ._math import reciprocal, sincos
from .contact import Keep, contact_line_lengths, contact_segments, flank_segments, mean_contact_length, pair_positions
from .errors import COLUMNS, error_terms, pair_deviations, ramp_slope, segment_means, smooth_ramp, stage_errors, tooth_table
from .faults import effective_roughness, stage_keep, tooth_in_mesh
from .friction import InletOil, NoFriction, effective_modulus, friction_loads
from .geometry import stage_geometry
from .stiffness import MeanStiffness, equivalent_mass, mesh_damping

N_DOF = 18
N_STATE = 2 * N_DOF + 1
ROT = {"m": 0, "p1": 1, "g1": 2, "p2": 3, "g2": 4, "L": 5}


def trans_index(body: int, axis: int) -> int:
    """Index in q of translation `axis` (0 x, 1 y, 2 z) of gear body 0..3 (p1, g1, p2, g2)."""
    return 6 + 3 * body + axis


class Model(NamedTuple):
    """Everything the vector field needs, derived once per simulation (SI)."""

    gearbox: object
    op: object
    geoms: tuple  # StageGeometry per stage
    omega_nom: jnp.ndarray  # (6,) nominal speeds (rad/s)
    mass: jnp.ndarray  # (18,) diagonal mass matrix (kg, kg m^2)
    l_mean: tuple  # mean contact length per stage (m)
    c_mesh: tuple  # mesh damping per stage (N s/m)
    e_eff: tuple  # effective modulus per stage (Pa)
    eta0: jnp.ndarray  # inlet dynamic viscosity (Pa s)
    alpha: jnp.ndarray  # pressure-viscosity coefficient at the oil temperature (1/Pa)
    k_p: jnp.ndarray  # controller gains
    k_i: jnp.ndarray
    feedforward: jnp.ndarray  # motor feed-forward torque (N m)
    drag: jnp.ndarray  # churning drag torque on the stage-2 gear (N m, `gearbox.Churning`)
    layout: "Layout"  # constant arrays of the fused vector field (`generalized_forces`)
    step: "StepConstants | None" = None  # held for the stages of one solver step (`for_step`)

    def for_step(self, t, y) -> "Model":
        """This model with the `StepConstants` of the solver step that starts at (t, y),
        for every stage of that step (`solvers.RK4Unrolled` calls it); unchanged where
        they have nothing to hold (no manufacturing errors)."""
        if self.layout.errors is None or not uses_errors(self.gearbox):
            return self
        return self._replace(step=step_constants(self, t, y[:N_DOF]))


# Indices in q of the two stages' pinion / gear rotations and the y (line of action), z
# (axial) and x (friction direction) translations of their bodies, as strided slices
# (XLA fuses a slice into its consumer; a gather by an index array is a kernel of its own).
_IP, _IG = slice(ROT["p1"], ROT["p2"] + 1, 2), slice(ROT["g1"], ROT["g2"] + 1, 2)
_XP, _XG = slice(trans_index(0, 0), trans_index(2, 0) + 1, 6), slice(trans_index(1, 0), trans_index(3, 0) + 1, 6)
_YP, _YG = slice(_XP.start + 1, _XP.stop + 1, 6), slice(_XG.start + 1, _XG.stop + 1, 6)
_ZP, _ZG = slice(_XP.start + 2, _XP.stop + 2, 6), slice(_XG.start + 2, _XG.stop + 2, 6)


class Layout(NamedTuple):
    """Constant arrays of the fused vector field, built once per simulation (SI).

    The pairs of both stages sit in one array of P = n_1 + n_2 pairs (stage 1 first),
    each with an approach and a recess flank (P, 2) and G Gauss points (P, 2, G), so one
    evaluation of the friction of both stages is a few array kernels instead of a chain
    per stage (benchmarks/README.md, "Forward cost"). Stage values have shape (2,),
    pair values (P,), flank intervals (P, 2).
    """

    r_bp: jnp.ndarray  # (2,) base radii (m)
    r_bg: jnp.ndarray
    tan_axial: jnp.ndarray  # (2,) hand * tan(beta_b): axial part of the deflection
    omega_p: jnp.ndarray  # (2,) nominal pinion / gear speeds (rad/s)
    omega_g: jnp.ndarray
    k_l: jnp.ndarray  # (2,) stiffness density (N/m per m of contact line)
    l_mean: jnp.ndarray  # (2,) mean contact length (m)
    c_mesh: jnp.ndarray  # (2,) mesh damping (N s/m)
    inv_cos_bb: jnp.ndarray  # (2,) 1/cos(beta_b): normal force from the transverse one
    offset: jnp.ndarray  # (P,) i p_bt + mesh phase (m)
    period: jnp.ndarray  # (P,) n_pairs p_bt (m)
    B: jnp.ndarray  # (P,) b tan(beta_b) (m)
    sin_bb: jnp.ndarray  # (P,) sin(beta_b), 1 for spur stages
    face: jnp.ndarray  # (P,) face width (m), spur contact length
    L_AC: jnp.ndarray  # (P,) (m)
    L_CB: jnp.ndarray  # (P,) L_AB - L_AC (m)
    cos_bb: jnp.ndarray  # (P,)
    e_eff: jnp.ndarray  # (P,) effective modulus (Pa)
    roughness: jnp.ndarray  # (P,) composite rms roughness (m)
    a_lo: jnp.ndarray  # (P, 2) flank intervals [a_lo, a_hi] (approach, recess) (m)
    a_hi: jnp.ndarray
    k_shaft: jnp.ndarray  # (3,) shaft stiffness (N m/rad), m-p1, g1-p2, g2-L
    c_shaft: jnp.ndarray  # (3,) shaft damping (N m s/rad)
    k_bearing: jnp.ndarray  # (12,) bearing stiffness (N/m)
    c_bearing: jnp.ndarray  # (12,) bearing damping (N s/m)
    f_const: jnp.ndarray  # (18,) motor feed-forward and load torques (N m)
    errors: "ErrorLayout | None" = None  # manufacturing errors of the gears (None: exact gears)


class ErrorLayout(NamedTuple):
    """Constant arrays of the manufacturing errors (`gearjax.model.errors`) of both stages.

    `pairs` ((H_1 + H_2, C'): the rows of stage 1, then those of stage 2): the deviations of
    every pairing of a pinion and a gear tooth over the stage's hunting period, `H =
    lcm(z_p, z_g)` mesh periods (row h pairs pinion tooth h mod z_p with gear tooth h mod
    z_g), one column per entry of `errors.pair_deviations` present (in its order: flank
    positions, profile slope, lead slope, the two wear depths; m), built from
    `errors.tooth_table` once per model, so a pair's deviations are one gather of one row
    (a table of lcm(z_p, z_g) rows per model: 2726 and 767 for the thesis gears, 10 100
    for coprime 100 and 101 teeth, each batch member of a `vmap` over errors its own);
    `runout` (4, 2): eccentricity and phase of the pinions,
    eccentricity and phase of the gears, per stage; `L_CD`, `L_CP` (P,) (m), and
    reciprocals (a division is a kernel of its own on XLA:CPU, a product fuses).
    """

    pairs: jnp.ndarray
    runout: jnp.ndarray
    L_CD: jnp.ndarray
    L_CP: jnp.ndarray
    inv_L_CD: jnp.ndarray  # (P,) 1/L_CD
    inv_B: jnp.ndarray  # (P,) 1/B (1 for a spur stage, 0 for a helical one whose B is 0)
    inv_period: jnp.ndarray  # (P,) 1/(n p_bt)


def uses_errors(gearbox) -> bool:
    """True when the equations of motion evaluate manufacturing errors: a gear has them
    and the mesh is not the linear `MeanStiffness` model (which ignores them)."""
    return (not isinstance(gearbox.mesh_stiffness, MeanStiffness)
            and any(stage_errors(s) is not None for s in gearbox.stages))


def _pair_columns(terms) -> list:
    """The entries of `errors.pair_deviations` that `terms` give, in its order."""
    z = np.zeros((1, len(terms)))
    return [k for k, v in pair_deviations(z, z, terms).items() if v is not None]


def _hunting_table(stage, T, terms):
    """(lcm(z_p, z_g), C') deviations of every pinion-gear tooth pairing of a stage from its
    `errors.tooth_table` T (see `ErrorLayout.pairs`)."""
    h = np.arange(math.lcm(stage.z_p, stage.z_g))
    dev = pair_deviations(T[h % stage.z_p], T[stage.z_p + h % stage.z_g], terms)
    return jnp.stack([dev[k] for k in _pair_columns(terms)], axis=1)


class StepConstants(NamedTuple):
    """What the manufacturing errors need of a solver step's start, found once there
    (`step_constants`) and held for the step's stages (`Model.for_step`).

    - Which teeth form each pair, and so its row of `ErrorLayout.pairs`. Held, a pair
      changes teeth where its position passes the middle of its stretch out of contact
      (`_wrap_point`) instead of where its contact begins, and in one step a pair moves a
      small part of that stretch (29 and 12 um of 1.8 and 1.2 mm on the thesis stages at
      1485 rpm and dt = 5 us), so a pair in contact anywhere in the step is formed by the
      same teeth as at its start: the held row gives the forces of a row found at each
      stage. (A pair out of contact carries no force whatever its row.)
    - The runout's angles (pinion, gear) x stage and their sines and cosines: a stage's
      are those of the start turned by the small angle between them (`_turn`).
    """

    wraps: jnp.ndarray  # (P,) periods each pair slot has passed, counted from `_wrap_point`
    rows: jnp.ndarray | None  # (P, C') each pair's deviations; None without per-tooth terms
    angle: jnp.ndarray  # (2, 2) runout angles at the step's start (rad)
    sin: jnp.ndarray  # (2, 2) their sines
    cos: jnp.ndarray  # (2, 2) their cosines


def _runout_angles(model, t, q):
    """(2, 2) the angles (rad) of the runout of the pinions and the gears, per stage."""
    L, ro = model.layout, model.layout.errors.runout
    return jnp.stack([L.omega_p * t + q[_IP] + ro[1], L.omega_g * t + q[_IG] + ro[3]])


def _turn(sin0, cos0, d):
    """The sine and cosine of a0 + d from those of a0 and the small angle d (rad): d's own
    by their series to d^7 and d^8, whose first terms left out are below 3e-15 for |d| <=
    0.1 rad (a step that turns a gear by 0.1 rad, 0.65 ms at the thesis input speed, is far
    beyond a stable RK4 step of this model); products and sums only, where a sine and a
    cosine of the whole angle take a range reduction."""
    d2 = d * d
    s = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))))
    c = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))))
    return sin0 * c + cos0 * s, cos0 * c - sin0 * s


def _wrap_point(model):
    """(P,) the position (m, on the pair's own period, negative) where a pair slot changes
    teeth for `StepConstants`: the middle of its stretch out of contact, between the end
    of its contact zone (L_CD + B, the spur line at B = 0) and the next period's start."""
    L, E = model.layout, model.layout.errors
    spur = np.array([s.spur for s in model.gearbox.stages])[_pair_stage(model.gearbox)[2]]
    return 0.5 * (E.L_CD + jnp.where(spur, 0.0, L.B) - L.period)


def _pair_rows(gearbox, E, wraps):
    """(P, C') each pair's row of `E.pairs` from the periods its slot has passed."""
    local, n_p, H, first = _tooth_rows(gearbox)
    seq = n_p * wraps - local  # an integer: mod H by floor((seq + 1/2) / H), exact for any rounding of 1/H
    return E.pairs[(first + seq - H * jnp.floor((seq + 0.5) * (1.0 / H))).astype(jnp.int32)]


def step_constants(model, t, q) -> StepConstants:
    """The `StepConstants` at time t and displacements q (18,) (`Model.for_step`)."""
    gb, L, E = model.gearbox, model.layout, model.layout.errors
    _, _, stage = _pair_stage(gb)
    s_along = L.r_bp * (L.omega_p * t + q[_IP])
    P_i = jnp.where(stage == 0, s_along[0], s_along[1]) + L.offset
    wraps = jnp.floor((P_i - _wrap_point(model)) * E.inv_period)
    angle = _runout_angles(model, t, q)
    sin, cos = sincos(angle)
    return StepConstants(wraps, _pair_rows(gb, E, wraps) if error_terms(gb) else None, angle, sin, cos)


def _tooth_rows(gearbox):
    """Static per-pair (P,) NumPy arrays: slot index in its stage, pairs in the stage, the
    stage's hunting period lcm(z_p, z_g) (mesh periods) and its first row in
    `ErrorLayout.pairs`."""
    st = gearbox.stages
    _, _, stage = _pair_stage(gearbox)
    local = np.concatenate([np.arange(s.n_pairs) for s in st]).astype(float)
    H = np.array([math.lcm(s.z_p, s.z_g) for s in st])
    first = np.array([0, H[0]])
    return local, np.array([s.n_pairs for s in st])[stage], H[stage].astype(float), first[stage]


def contact_forces(lam, lam_dot, DL, seg, dev, L_CD, inv_B, spur, k_l, c_mesh, l_sum, s_dot, law, eps):
    """Force of every contact segment (N, the shape of `seg.length`: pairs x flanks) of
    pairs with manufacturing errors (docs/model/errors.md).

    The deflection of pair i at transverse position u is `d_i(u) = lam + e_i + a_i (u -
    L_CD/2) + b_i ((DL_i - u)/B - 1/2)`, linear along the contact line: `lam` the mesh
    deflection with the runout (m), and from `dev` (`errors.pair_deviations`, None where
    absent) `e_i` the flank positions of its two teeth, `a_i = (f_Ha,p - f_Ha,g) / L_CD`
    from the profile slopes and `b_i = f_Hb,p + f_Hb,g` the lead slopes (helical, `inv_B`
    = 1/B; a spur pair's line spans the face at u = DL, so there the lead term runs from
    -b/2 to b/2 along it, as it does on a helical pair whose B is 0, `inv_B` = 0). `L_CD`
    is the pair `(L_CD, 1/L_CD)`. The stiffness force of a segment of length l is `k_l l
    mean(h(d))`, the damping force `c_mesh (lam_dot + a_i s_dot) l mean(h'(d)) / L_sum`
    (`errors.segment_means`, closed form; `law=False`: the linear law, h(d) = d). Pair arrays (n,) broadcast against segment arrays (n, 2).
    **Returns** `(forces, mean h'(d) of each segment, force per unit contact-line
    length)`, the second 1 in contact and 0 apart.
    """
    base = lam if dev["e"] is None else lam + dev["e"]
    a = None
    if dev["slope"] is not None:
        a = dev["slope"] * L_CD[1]
        base = base - 0.5 * dev["slope"]
    b = dev["lead"]
    spur = np.asarray(spur)
    if spur.ndim == 0:
        spur = np.full(np.shape(DL), bool(spur))
    if a is None and (b is None or spur.all()):  # constant along every line
        d_lo = d_hi = base[:, None] + 0.0 * seg.mid
    else:
        g_h = (0.0 if a is None else a) - (0.0 if b is None else b * inv_B)  # slope in u of a helical pair
        c_h = base if b is None else base + b * (DL * inv_B - 0.5)
        lo_h = c_h[:, None] + g_h[:, None] * (seg.mid - seg.half) if jnp.ndim(g_h) else c_h[:, None] + 0.0 * seg.mid
        hi_h = c_h[:, None] + g_h[:, None] * (seg.mid + seg.half) if jnp.ndim(g_h) else lo_h
        c_s = (base if a is None else base + a * DL)[:, None]  # spur: the line at u = DL, lead across it
        half_b = 0.0 if b is None else 0.5 * b[:, None]
        lo_s, hi_s = c_s - half_b + 0.0 * seg.mid, c_s + half_b + 0.0 * seg.mid
        if b is not None and not spur.all():
            # a helical pair whose B is 0 (inv_B = 0: a helix angle traced to 0) has the spur
            # line, at u = DL with the lead term from -b/2 to b/2; its helical form gives
            # -b/2 at both ends, so only the upper end moves, by b (no select: a product)
            hi_h = hi_h + (b * (jnp.asarray(inv_B) == 0.0))[:, None]
        if spur.all():
            d_lo, d_hi = lo_s, hi_s
        elif not spur.any():
            d_lo, d_hi = lo_h, hi_h
        else:
            d_lo, d_hi = jnp.where(spur[:, None], lo_s, lo_h), jnp.where(spur[:, None], hi_s, hi_h)
    if law and d_lo is d_hi:  # constant along every line: the law itself, no mean to take
        mean_h, mean_dh = smooth_ramp(d_lo, eps), ramp_slope(d_lo, eps)
    elif law:
        mean_h, mean_dh = segment_means(d_lo, d_hi, eps)
    else:
        mean_h, mean_dh = 0.5 * (d_lo + d_hi), jnp.ones_like(d_lo)
    rate = lam_dot if a is None else lam_dot + a * s_dot
    per_length = k_l[:, None] * mean_h + (c_mesh * rate * reciprocal(_max(l_sum, 1e-9)))[:, None] * mean_dh
    return seg.length * per_length, mean_dh, per_length


def _unrolled_sum(x):
    """Sum of a short 1-D `x` as adds of its elements in order: elementwise operations that
    XLA:CPU fuses into the kernel that reads the sum, where a reduction ends a kernel (the
    per-stage sums of the pair values; benchmarks/README.md, "Manufacturing errors")."""
    out = x[0]
    for i in range(1, x.shape[0]):
        out = out + x[i]
    return out


def _pair_stage(gearbox):
    """Static pair structure: (n_1, P, stage index of each pair (P,) as NumPy)."""
    n = [s.n_pairs for s in gearbox.stages]
    return n[0], n[0] + n[1], np.repeat([0, 1], n)


def build_layout(gearbox, geoms, omega, l_mean, c_mesh, e_eff, feedforward, load_torque, drag=0.0) -> Layout:
    """The `Layout` of `gearbox` (see there); arguments as derived in `build_model`."""
    st = gearbox.stages
    n1, P, stage = _pair_stage(gearbox)
    local = np.concatenate([np.arange(s.n_pairs) for s in st])

    def stages(f):
        return jnp.stack([jnp.asarray(f(j), dtype=float) for j in range(2)])

    def expand(x):  # (2, ...) stage values -> (P, ...); a concatenation of broadcasts, not
        # an index gather, so that under vmap the batch axis stays the leading one
        return jnp.concatenate([jnp.broadcast_to(x[j], (s.n_pairs,) + x.shape[1:]) for j, s in enumerate(st)])

    def pairs(f):
        return expand(stages(f))

    a_lo, a_hi = [], []
    for s, g in zip(st, geoms):
        a1, a2 = s.wear_depth, g.L_CD - s.wear_depth_gear
        split = jnp.clip(g.L_CP, a1, a2)  # approach C..P and recess P..D (flank_segments)
        a_lo.append(jnp.stack([a1, split]))
        a_hi.append(jnp.stack([split, a2]))
    tan_axial = stages(lambda j: st[j].hand * jnp.tan(geoms[j].beta_b))
    r_bp, r_bg = stages(lambda j: geoms[j].r_bp), stages(lambda j: geoms[j].r_bg)
    spur = np.array([s.spur for s in st])[stage]
    return Layout(
        r_bp=r_bp, r_bg=r_bg, tan_axial=tan_axial,
        omega_p=omega[_IP], omega_g=omega[_IG],
        k_l=stages(lambda j: st[j].stiffness_density), l_mean=jnp.stack(l_mean), c_mesh=jnp.stack(c_mesh),
        inv_cos_bb=1.0 / stages(lambda j: jnp.cos(geoms[j].beta_b)),
        offset=pairs(lambda j: geoms[j].p_bt) * local + pairs(lambda j: st[j].mesh_phase),
        period=pairs(lambda j: geoms[j].p_bt * st[j].n_pairs), B=pairs(lambda j: geoms[j].B),
        sin_bb=jnp.where(spur, 1.0, pairs(lambda j: jnp.sin(geoms[j].beta_b))), face=pairs(lambda j: st[j].b),
        L_AC=pairs(lambda j: geoms[j].L_AC), L_CB=pairs(lambda j: geoms[j].L_AB - geoms[j].L_AC),
        cos_bb=pairs(lambda j: jnp.cos(geoms[j].beta_b)), e_eff=expand(jnp.stack(e_eff)),
        roughness=pairs(lambda j: effective_roughness(st[j], geoms[j])),
        a_lo=expand(jnp.stack(a_lo)), a_hi=expand(jnp.stack(a_hi)),
        k_shaft=jnp.stack([jnp.asarray(sh.stiffness, dtype=float) for sh in gearbox.shafts]),
        c_shaft=jnp.stack([jnp.asarray(sh.damping, dtype=float) for sh in gearbox.shafts]),
        k_bearing=jnp.concatenate([br.stiffness for br in gearbox.bearings]),
        c_bearing=jnp.concatenate([br.damping for br in gearbox.bearings]),
        f_const=jnp.zeros(N_DOF).at[0].set(feedforward).at[ROT["g2"]].set(-drag).at[5].set(-load_torque),
        errors=_error_layout(gearbox, geoms, pairs) if uses_errors(gearbox) else None,
    )


def _error_layout(gearbox, geoms, pairs) -> ErrorLayout:
    """`ErrorLayout` of a gearbox with manufacturing errors (stages without any get zeros)."""
    from .errors import GearErrors

    tables, runout = [], []
    terms = error_terms(gearbox)
    for s, g in zip(gearbox.stages, geoms):
        if stage_errors(s) is None:
            s = eqx_tree_at_errors(s, GearErrors(z=s.z_p), GearErrors(z=s.z_g))
        tables.append(_hunting_table(s, tooth_table(s, g, terms), terms) if terms
                      else jnp.zeros((math.lcm(s.z_p, s.z_g), 0)))
        ep, eg = stage_errors(s)
        runout.append(jnp.stack([jnp.asarray(x, dtype=float) for x in (ep.runout, ep.runout_phase, eg.runout,
                                                                       eg.runout_phase)]))
    _, _, stage = _pair_stage(gearbox)
    spur = np.array([s.spur for s in gearbox.stages])[stage]
    L_CD, B = pairs(lambda j: geoms[j].L_CD), pairs(lambda j: geoms[j].B)
    return ErrorLayout(pairs=jnp.concatenate(tables), runout=jnp.stack(runout, axis=1), L_CD=L_CD,
                       L_CP=pairs(lambda j: geoms[j].L_CP), inv_L_CD=1.0 / L_CD,
                       inv_B=_inv_B(B, spur),
                       inv_period=1.0 / pairs(lambda j: geoms[j].p_bt * gearbox.stages[j].n_pairs))


def _inv_B(B, spur):
    """`1/B` for `contact_forces`: 1 on a spur stage, 0 on a helical one whose B is 0 (a
    helix angle traced to 0), with a safe divisor so the derivative stays finite."""
    return jnp.where(spur, 1.0, jnp.where(B > 0, 1.0 / jnp.where(B > 0, B, 1.0), 0.0))


def eqx_tree_at_errors(stage, ep, eg):
    """`stage` with the errors `ep`, `eg` on its pinion and gear."""
    import equinox as eqx

    return eqx.tree_at(lambda s: (s.errors_p, s.errors_g), stage, (ep, eg), is_leaf=lambda x: x is None)


def build_model(gearbox, op) -> Model:
    """Derive geometry, masses, damping and controller gains for `gearbox` at `op`."""
    geoms = tuple(stage_geometry(s) for s in gearbox.stages)
    ratios = jnp.asarray(gearbox.speed_ratios())
    omega = op.speed * ratios
    s1, s2 = gearbox.stages
    inertias = jnp.stack([jnp.asarray(gearbox.motor.inertia, float), s1.inertia_p, s1.inertia_g,
                          s2.inertia_p, s2.inertia_g, jnp.asarray(gearbox.load_inertia, float)])
    masses = jnp.stack([s1.mass_p, s1.mass_g, s2.mass_p, s2.mass_g])
    mass = jnp.concatenate([inertias, jnp.repeat(masses, 3)])
    l_mean, c_mesh, e_eff = [], [], []
    for s, g in zip(gearbox.stages, geoms):
        lm = mean_contact_length(g, s.wear_depth, s.b, s.spur, s.wear_depth_gear)
        m_e = equivalent_mass(g.r_bp, g.r_bg, s.inertia_p, s.inertia_g)
        l_mean.append(lm)
        c_mesh.append(mesh_damping(s.damping_ratio, s.stiffness_density * lm, m_e))
        e_eff.append(effective_modulus(s.young_modulus, s.poisson_ratio, s.young_modulus, s.poisson_ratio))
    j_eq = jnp.sum(inertias * ratios**2)
    wc, zeta = gearbox.motor.bandwidth, gearbox.motor.zeta
    drag = gearbox.churning.torque(gearbox, op)
    # the feed-forward carries the load and the churning drag (both on output-speed bodies)
    feedforward = (op.load_torque + drag) * ratios[-1]
    return Model(
        gearbox=gearbox, op=op, geoms=geoms, omega_nom=omega, mass=mass,
        l_mean=tuple(l_mean), c_mesh=tuple(c_mesh), e_eff=tuple(e_eff),
        eta0=gearbox.oil.dynamic_viscosity(op.oil_temperature),
        alpha=gearbox.oil.pressure_viscosity_at(op.oil_temperature),
        k_p=2 * zeta * wc * j_eq, k_i=wc**2 * j_eq, feedforward=feedforward, drag=drag,
        layout=build_layout(gearbox, geoms, omega, l_mean, c_mesh, e_eff, feedforward, op.load_torque, drag),
    )


class StaticMeshLoad(NamedTuple):
    """The nominal, friction-free static load of one stage (`static_mesh_loads`)."""

    omega_p: float  # nominal pinion speed (rad/s)
    omega_g: float  # nominal gear speed (rad/s)
    pinion_torque: float  # torque the pinion transmits (N m)
    normal_force: float  # total normal tooth force, pinion torque / (r_bp cos beta_b) (N)
    load_per_length: float  # normal force over the mean total contact-line length (N/m)


def static_mesh_loads(model: Model) -> tuple:
    """Per stage, a `StaticMeshLoad`: the nominal speeds and the static torque, normal
    force and load per unit length that the output torque and the churning drag (both on
    the output shaft) put on the mesh, with lossless stages (torque times the tooth ratio).
    The quantities the friction's along-the-path studies take; concrete floats."""
    gb = model.gearbox
    s1, s2 = gb.stages
    w = np.asarray(model.omega_nom, dtype=float)
    T_out = float(model.op.load_torque) + float(model.drag)
    T_p2 = T_out * float(s2.z_p) / float(s2.z_g)
    torques = (T_p2 * float(s1.z_p) / float(s1.z_g), T_p2)
    out = []
    for j, g in enumerate(model.geoms):
        F_n = torques[j] / float(g.r_bp) / float(jnp.cos(g.beta_b))
        out.append(StaticMeshLoad(float(w[1 + 2 * j]), float(w[2 + 2 * j]), torques[j], F_n,
                                  F_n / float(model.l_mean[j])))
    return tuple(out)


def inlet_oil(model: Model) -> InletOil:
    """The oil's inlet state the friction models read (`friction.InletOil`)."""
    return InletOil(model.eta0, model.alpha)


class StageState(NamedTuple):
    """Mesh quantities of one stage at one instant."""

    deflection: jnp.ndarray  # lambda (m), along the line of action incl. axial term
    l_sum: jnp.ndarray  # total contact-line length (m)
    stiffness: jnp.ndarray  # K_t (N/m)
    force: jnp.ndarray  # F = K lambda + C dlambda/dt (N), = F_n cos(beta_b)
    friction_force: jnp.ndarray  # F_f (N)
    friction_torque_p: jnp.ndarray  # T_fp (N m)
    friction_torque_g: jnp.ndarray  # T_fg (N m)
    friction_power: jnp.ndarray  # W (<= 0)


def stage_state(model: Model, j: int, t, q, v, friction=None) -> StageState:
    """Mesh deflection, stiffness, force and friction loads of stage j (0 or 1)."""
    gb = model.gearbox
    s, g = gb.stages[j], model.geoms[j]
    ip, ig = (ROT["p1"], ROT["g1"]) if j == 0 else (ROT["p2"], ROT["g2"])
    bp, bg = 2 * j, 2 * j + 1
    sign_tan = s.hand * jnp.tan(g.beta_b)

    def lam(x):
        return (g.r_bp * x[ip] - g.r_bg * x[ig] + x[trans_index(bp, 1)] - x[trans_index(bg, 1)]
                + sign_tan * (x[trans_index(bp, 2)] - x[trans_index(bg, 2)]))

    defl, defl_dot = lam(q), lam(v)
    s_along = g.r_bp * (model.omega_nom[ip] * t + q[ip])
    DL = pair_positions(s_along, g.p_bt, s.n_pairs, s.mesh_phase)
    keep = stage_keep(s, g, s_along, DL)
    friction = gb.friction if friction is None else friction
    ms = gb.mesh_stiffness
    wp = model.omega_nom[ip] + v[ip]
    wg = model.omega_nom[ig] + v[ig]
    w_seg = None
    if model.layout.errors is not None and uses_errors(gb):  # pair by pair (`contact_forces`, docs/model/errors.md)
        from .errors import GearErrors, runout_deflection

        if stage_errors(s) is None:
            s = eqx_tree_at_errors(s, GearErrors(z=s.z_p), GearErrors(z=s.z_g))
        T = tooth_table(s, g)
        kp = tooth_in_mesh(s_along, g.p_bt, s.n_pairs, s.mesh_phase, s.z_p)
        kg = tooth_in_mesh(s_along, g.p_bt, s.n_pairs, s.mesh_phase, s.z_g)
        dev = pair_deviations(T[kp], T[s.z_p + kg], COLUMNS)
        a1, a2 = dev["wear_p"], g.L_CD - dev["wear_g"]
        split = jnp.clip(g.L_CP, a1, a2)
        sbb = jnp.sin(g.beta_b)
        left = contact_segments(DL, a1, split, g.B, sbb, s.b, s.spur, keep, friction.n_gauss)
        right = contact_segments(DL, split, a2, g.B, sbb, s.b, s.spur, keep, friction.n_gauss)
        segs = (left, right)
        both = left._replace(length=jnp.stack([left.length, right.length], 1), mid=jnp.stack([left.mid, right.mid], 1),
                             half=jnp.stack([left.half, right.half], 1))
        l_sum = jnp.sum(both.length)
        K = ms.stiffness(s.stiffness_density, l_sum, model.l_mean[j])
        r, r_dot = runout_deflection(s, model.omega_nom[ip] * t + q[ip], model.omega_nom[ig] * t + q[ig], wp, wg)
        n = s.n_pairs
        F_seg, _, _ = contact_forces(jnp.full(n, defl + r), jnp.full(n, defl_dot + r_dot), DL, both, dev,
                                     (g.L_CD, 1.0 / g.L_CD), jnp.full(n, _inv_B(g.B, s.spur)), s.spur,
                                     jnp.full(n, s.stiffness_density), model.c_mesh[j], l_sum, g.r_bp * wp,
                                     ms.contact_loss, ms.contact_smoothing)
        F = jnp.sum(F_seg)
        # each pair's load on its own contact length, as the fused form has it
        w = _max(jnp.sum(F_seg, axis=1) / jnp.cos(g.beta_b), 0.0) * reciprocal(_max(jnp.sum(both.length, axis=1), 1e-9))
        w_seg = jnp.concatenate([w, w])
    else:
        l_sum = jnp.sum(contact_line_lengths(DL, g, s.wear_depth, s.spur, s.b, s.wear_depth_gear, keep))
        K = ms.stiffness(s.stiffness_density, l_sum, model.l_mean[j])
        if ms.contact_loss:
            F = (K * smooth_ramp(defl, ms.contact_smoothing)
                 + model.c_mesh[j] * defl_dot * ramp_slope(defl, ms.contact_smoothing))
        else:
            F = K * defl + model.c_mesh[j] * defl_dot
        segs = None
    if isinstance(friction, NoFriction):
        zero = jnp.zeros(())
        ff = tp = tg = pw = zero
    else:
        if segs is None:
            segs = flank_segments(DL, g, s.wear_depth, s.spur, s.b, s.wear_depth_gear, keep, friction.n_gauss)
        ff, tp, tg, pw = friction_loads(friction, segs, g, wp, wg, F / jnp.cos(g.beta_b), l_sum,
                                        model.e_eff[j], inlet_oil(model), effective_roughness(s, g), w_seg)
    return StageState(defl, l_sum, K, F, ff, tp, tg, pw)



def mesh_forces(model: Model, j: int, st: StageState):
    """Generalised forces (18,) of stage j's mesh force and friction loads (`st`)."""
    s, g = model.gearbox.stages[j], model.geoms[j]
    ip, ig = (1, 2) if j == 0 else (3, 4)
    bp, bg = 2 * j, 2 * j + 1
    axial = s.hand * jnp.tan(g.beta_b) * st.force
    f = jnp.zeros(N_DOF)
    f = f.at[ip].add(-(g.r_bp * st.force + st.friction_torque_p))
    f = f.at[ig].add(g.r_bg * st.force + st.friction_torque_g)
    f = f.at[trans_index(bp, 1)].add(-st.force).at[trans_index(bg, 1)].add(st.force)
    f = f.at[trans_index(bp, 2)].add(-axial).at[trans_index(bg, 2)].add(axial)
    f = f.at[trans_index(bp, 0)].add(st.friction_force).at[trans_index(bg, 0)].add(-st.friction_force)
    return f


def _keep_of_pairs(gearbox, geoms, s_along, DL, n1):
    """`Keep` (P,) of both stages' pairs, or None when neither stage has a breakage."""
    if all(s.breakage is None for s in gearbox.stages):
        return None
    parts = []
    for j, sl in enumerate((slice(0, n1), slice(n1, None))):
        k = stage_keep(gearbox.stages[j], geoms[j], s_along[j], DL[sl])
        if k is None:
            one = jnp.ones_like(DL[sl])
            k = Keep(one, jnp.zeros_like(one), one)
        parts.append(k)
    return Keep(*(jnp.concatenate([a, b]) for a, b in zip(*parts)))


def contact_share(model: Model, t, q, v):
    """Share of each stage's contact-line length that is in contact (2,): the length-weighted
    mean of the contact law's slope h'(d) (`errors.smooth_ramp`), 1 when every pair is
    loaded, below 1 while pairs separate (manufacturing errors, or a mesh thrown apart)."""
    return generalized_forces(model, t, q, v, 0.0, share=True)


def generalized_forces(model: Model, t, q, v, e_int, friction=None, share: bool = False):
    """Right-hand side `f(t, q, v)` of `M q'' = f` (N, N m), including motor and load
    (`share=True`: the `contact_share` of the two stages instead).

    Fused form: both stages' pairs, flanks and Gauss points are evaluated as one array
    (`Layout`), so an evaluation is a few XLA kernels. It equals the per-stage sum of
    `mesh_forces(stage_state(...))` plus the shaft, bearing, motor and load terms to
    rounding (tests/test_dynamics.py checks 1e-11 for every friction model, wear,
    breakage mode and a spur stage).
    """
    gb, L = model.gearbox, model.layout
    friction = gb.friction if friction is None else friction
    n1, P, stage = _pair_stage(gb)
    is0 = stage == 0

    def per_pair(x):  # (2,) stage values -> (P,)
        return jnp.where(is0, x[0], x[1])

    def stage_sums(x):  # (P,) pair values -> (2,) per-stage sums, by slices: a product with a
        # stage indicator is rewritten to a dot product under vmap and in forward mode, which
        # XLA:CPU hands to a library call, twice as slow under jacfwd (benchmarks/README.md);
        # the slices added one by one, not reduced, so that no sum ends a kernel of its own
        return jnp.stack([_unrolled_sum(x[:n1]), _unrolled_sum(x[n1:])])

    def deflection(x):
        return L.r_bp * x[_IP] - L.r_bg * x[_IG] + x[_YP] - x[_YG] + L.tan_axial * (x[_ZP] - x[_ZG])

    defl, defl_dot = deflection(q), deflection(v)
    s_along = L.r_bp * (L.omega_p * t + q[_IP])  # (2,)
    DL = jnp.mod(per_pair(s_along) + L.offset, L.period)  # (P,)
    keep = _keep_of_pairs(gb, model.geoms, s_along, DL, n1)
    if keep is not None:
        keep = Keep(*(k[:, None] for k in keep))
    spur = np.array([s.spur for s in gb.stages])[stage]
    E = L.errors if uses_errors(gb) else None  # a linearised copy (`MeanStiffness`) ignores them
    a_lo, a_hi = L.a_lo, L.a_hi
    if E is not None:  # the teeth in each pair slot (`faults.tooth_in_mesh`): pinion tooth seq mod
        # z_p, gear tooth seq mod z_g, both given by seq mod lcm(z_p, z_g), the row of the pairing
        P_i = per_pair(s_along) + L.offset
        held = model.step  # the teeth of each pair held for a solver step (`StepConstants`)
        wraps = jnp.floor(P_i * E.inv_period) if held is None else held.wraps
        DL = P_i - wraps * L.period  # the same position, with the wrap count it shares with the tooth index
        terms = error_terms(gb)
        dev = {"e": None, "slope": None, "lead": None, "wear_p": None}
        if terms:
            D = _pair_rows(gb, E, wraps) if held is None else held.rows
            dev.update({k: D[:, i] for i, k in enumerate(_pair_columns(terms))})
        if dev["wear_p"] is not None:  # per-tooth wear
            a1, a2 = dev["wear_p"], E.L_CD - dev["wear_g"]
            split = jnp.clip(E.L_CP, a1, a2)
            a_lo, a_hi = jnp.stack([a1, split], axis=1), jnp.stack([split, a2], axis=1)

    def segments(is_spur):
        return contact_segments(DL[:, None], a_lo, a_hi, L.B[:, None], L.sin_bb[:, None], L.face[:, None],
                                is_spur, keep, friction.n_gauss)

    if spur.all() or not spur.any():
        segs = segments(bool(spur.all()))
    else:  # one spur and one helical stage
        a, b = segments(True), segments(False)
        segs = a._replace(length=jnp.where(spur[:, None], a.length, b.length),
                          u=jnp.where(spur[:, None, None], a.u, b.u),
                          mid=jnp.where(spur[:, None], a.mid, b.mid), half=jnp.where(spur[:, None], a.half, b.half))
    l_sum = stage_sums(jnp.sum(segs.length, axis=1))  # (2,)
    ms = gb.mesh_stiffness
    if E is not None:  # pair by pair (`contact_forces`)
        wp_abs, wg_abs = L.omega_p + v[_IP], L.omega_g + v[_IG]
        ro = E.runout
        # (pinion, gear) x stage, summed over the gears: the sums end a kernel, so each cosine
        # and sine is evaluated once and not again in every kernel that reads r
        angle = _runout_angles(model, t, q)
        amp = jnp.stack([ro[0], ro[2]])
        if held is None:  # vectorised; jnp.sin and jnp.cos are calls per element (`_math`)
            sin, cos = sincos(angle)
        else:
            sin, cos = _turn(held.sin, held.cos, angle - held.angle)
        r = amp[0] * cos[0] + amp[1] * cos[1]
        r_dot = -(amp[0] * sin[0] * wp_abs + amp[1] * sin[1] * wg_abs)
        F_seg, in_contact, _ = contact_forces(per_pair(defl + r), per_pair(defl_dot + r_dot), DL, segs, dev,
                                           (E.L_CD, E.inv_L_CD), E.inv_B, spur, per_pair(L.k_l), per_pair(L.c_mesh),
                                           per_pair(l_sum),
                                           per_pair(L.r_bp * wp_abs), ms.contact_loss, ms.contact_smoothing)
        # the stage sums and the friction loads read it (XLA:CPU drops an optimization
        # barrier before fusion, so one here compiled to the same program)
        F_pair = jnp.sum(F_seg, axis=1)
        F = stage_sums(F_pair)
        if share:
            return stage_sums(jnp.sum(segs.length * in_contact, axis=1)) * reciprocal(_max(l_sum, 1e-12))
    else:
        K = ms.stiffness(L.k_l, l_sum, L.l_mean)
        if ms.contact_loss:
            h, dh = smooth_ramp(defl, ms.contact_smoothing), ramp_slope(defl, ms.contact_smoothing)
            F = K * h + L.c_mesh * defl_dot * dh
        else:
            h, dh = defl, jnp.ones_like(defl)
            F = K * defl + L.c_mesh * defl_dot
        if share:
            return dh
    if isinstance(friction, NoFriction):
        zero = jnp.zeros(2)
        return _assemble(model, q, v, e_int, F, zero, zero, zero)
    # friction_loads of both stages at once (see there for the formulas)
    if E is not None:  # each pair's load on its own contact length; the sum over the flanks
        # ends a kernel, so the friction kernel reads the loads instead of evaluating the contact law
        # again at every Gauss point (benchmarks/README.md, "Manufacturing errors")
        l_pair = jnp.sum(segs.length, axis=1)
        w_pair = (_max(F_pair * per_pair(L.inv_cos_bb), 0.0) * reciprocal(_max(l_pair, 1e-9)))[:, None]
    else:
        w = _max(F * L.inv_cos_bb, 0.0) * reciprocal(_max(l_sum, 1e-9))  # N/m per stage
        w_pair = per_pair(w)[:, None]
    if friction.n_nodes:  # the integrand at fixed nodes (`friction.stage_series`): once per stage, or
        # once per pair where manufacturing errors give each pair its own load
        ff_pair, tp_pair = _stage_friction(model, friction, w if E is None else w_pair[:, 0], L.omega_p + v[_IP],
                                           L.omega_g + v[_IG], segs, n1, per_pair=E is not None)
    else:
        wp = per_pair(L.omega_p + v[_IP])[:, None]
        wg = per_pair(L.omega_g + v[_IG])[:, None]
        ff_pair, tp_pair = friction.segment_loads(
            segs.mid, segs.half, segs.length, w_pair, wp, wg, L.L_AC[:, None], L.L_CB[:, None], L.cos_bb[:, None],
            L.e_eff[:, None], L.roughness[:, None], inlet_oil(model))
    ff, tp = stage_sums(ff_pair), stage_sums(tp_pair)  # F_f, T_fp (2,)
    # T_fg = sum qm rho_g with rho_p + rho_g = L_AB at every point: one sum fewer
    tg = stage_sums((L.L_AC + L.L_CB) * ff_pair - tp_pair)
    return _assemble(model, q, v, e_int, F, ff, tp, tg)


def _stage_friction(model: Model, friction, w, omega_p, omega_g, segs, n1, per_pair: bool = False):
    """Friction force and pinion torque of each pair (P,) of both stages from the series
    of the friction integrand (`friction.stage_series`, `friction.segment_shares`): `w`
    the load per unit length of each stage (2,), or of each pair (P,) with `per_pair`
    (one series per pair); the speeds (2,) per stage; `segs` the fused (P, 2) segments;
    n1 pairs in stage 1."""
    from .friction import segment_shares, stage_series

    g = model.geoms
    L = model.layout
    n2 = L.roughness.shape[0] - n1

    def expand(x):  # (2, ...) -> (P, ...), a concatenation of broadcasts (see `build_layout`)
        return jnp.concatenate([jnp.broadcast_to(x[0], (n1,) + x.shape[1:]), jnp.broadcast_to(x[1], (n2,) + x.shape[1:])])

    def stages(f):
        return jnp.stack([jnp.asarray(f(j), dtype=float) for j in range(2)])

    per_stage = [omega_p, omega_g, stages(lambda j: g[j].L_AC), stages(lambda j: g[j].L_AB - g[j].L_AC),
                 stages(lambda j: g[j].L_CP), stages(lambda j: g[j].L_CD), stages(lambda j: jnp.cos(g[j].beta_b)),
                 jnp.stack(model.e_eff), L.roughness[jnp.array([0, n1])]]
    if per_pair:
        series = stage_series(friction, friction.n_nodes, w, *map(expand, per_stage), inlet_oil(model))
        w_pair = w
    else:
        series = stage_series(friction, friction.n_nodes, w, *per_stage, inlet_oil(model))
        series = type(series)(*map(expand, series))
        w_pair = expand(w)
    a, b = segment_shares(series, segs.mid, segs.half, segs.length)
    return w_pair * a, w_pair * b


def _assemble(model: Model, q, v, e_int, F, ff, tp, tg):
    """Generalised forces (18,) from the two stages' mesh force F, friction force ff and
    friction torques tp, tg (each (2,)), plus the shafts, bearings, motor and load: the sum
    of `mesh_forces` over the stages and the linear terms of `generalized_forces_by_stage`,
    written as one concatenation (one XLA kernel; a scatter per term costs a kernel each)."""
    L = model.layout
    torque = L.k_shaft * (q[0:6:2] - q[1:6:2]) + L.c_shaft * (v[0:6:2] - v[1:6:2])  # m-p1, g1-p2, g2-L
    motor = model.k_i * e_int - model.k_p * v[0]  # PI on the speed error -v[0]
    mesh = jnp.stack([-(L.r_bp * F + tp), L.r_bg * F + tg], axis=1).reshape(4)  # p1, g1, p2, g2
    rot = (jnp.stack([-torque, torque], axis=1).reshape(6) + L.f_const[:6]
           + jnp.concatenate([motor[None], mesh, jnp.zeros(1)]))
    pinion = jnp.stack([ff, -F, -L.tan_axial * F], axis=1)  # (2, 3): x, y, z forces on p1, p2
    trans = jnp.stack([pinion, -pinion], axis=1).reshape(12) - L.k_bearing * q[6:] - L.c_bearing * v[6:]
    return jnp.concatenate([rot, trans])


def generalized_forces_by_stage(model: Model, t, q, v, e_int, friction=None):
    """`generalized_forces` assembled stage by stage from `stage_state` and `mesh_forces`
    (the readable form; a cross-check of the fused one in the tests)."""
    gb = model.gearbox
    f = jnp.zeros(N_DOF)
    # shafts / couplings between rotating bodies (m-p1, g1-p2, g2-L)
    for k, (a, b) in enumerate(((0, 1), (2, 3), (4, 5))):
        sh = gb.shafts[k]
        torque = sh.stiffness * (q[a] - q[b]) + sh.damping * (v[a] - v[b])
        f = f.at[a].add(-torque).at[b].add(torque)
    # meshes
    for j in range(2):
        f = f + mesh_forces(model, j, stage_state(model, j, t, q, v, friction))
    # bearings
    k_b = jnp.concatenate([br.stiffness for br in gb.bearings])
    c_b = jnp.concatenate([br.damping for br in gb.bearings])
    f = f.at[6:].add(-k_b * q[6:] - c_b * v[6:])
    # motor (PI on speed + feed-forward) and load
    err = -v[0]
    f = f.at[0].add(model.feedforward + model.k_p * err + model.k_i * e_int)
    f = f.at[ROT["g2"]].add(-model.drag)
    f = f.at[5].add(-model.op.load_torque)
    return f


def vector_field(t, y, model: Model):
    """`dy/dt` of the 37-value state (diffrax signature `(t, y, args)`), with the fused
    `generalized_forces`: on XLA:CPU the faster form for one trajectory, under `vmap`, in
    reverse mode (`jax.grad`) and in forward mode (`jax.jacfwd`) (benchmarks/README.md)."""
    q, v, e_int = y[:N_DOF], y[N_DOF:2 * N_DOF], y[2 * N_DOF]
    acc = generalized_forces(model, t, q, v, e_int) / model.mass
    return jnp.concatenate([v, acc, (-v[0])[None]])


def vector_field_by_stage(t, y, model: Model):
    """`vector_field` with `generalized_forces_by_stage`, the readable per-stage form
    (`simulate(form="by_stage")`); slower than the fused one everywhere since the friction
    coefficient became one kernel (benchmarks/README.md)."""
    q, v, e_int = y[:N_DOF], y[N_DOF:2 * N_DOF], y[2 * N_DOF]
    acc = generalized_forces_by_stage(model, t, q, v, e_int) / model.mass
    return jnp.concatenate([v, acc, (-v[0])[None]])


# The vector fields as jitted functions: a solver calls them several times per step (RK4 four
# times), and the trace of each call is then one cached trace instead of one per call: tracing
# `simulate` took 2.05 s instead of 2.58 s (benchmarks/README.md, "Start-up"); XLA inlines
# the calls, so the compiled step is the same
FORMS = {"fused": (eqx.filter_jit(vector_field), generalized_forces),
         "by_stage": (eqx.filter_jit(vector_field_by_stage), generalized_forces_by_stage)}


def total_energy(model: Model, t, y):
    """Kinetic + elastic energy (J) with the mesh stiffness of `model` at time t. Exact
    invariant only for constant stiffness, no damping, no friction, no external torque."""
    q, v = y[:N_DOF], y[N_DOF:2 * N_DOF]
    gb = model.gearbox
    vel = v.at[:6].add(model.omega_nom)
    e = 0.5 * jnp.sum(model.mass * vel**2)
    for k, (a, b) in enumerate(((0, 1), (2, 3), (4, 5))):
        e = e + 0.5 * gb.shafts[k].stiffness * (q[a] - q[b]) ** 2
    k_b = jnp.concatenate([br.stiffness for br in gb.bearings])
    e = e + 0.5 * jnp.sum(k_b * q[6:] ** 2)
    for j in range(2):
        st = stage_state(model, j, t, q, v, NoFriction())
        e = e + 0.5 * st.stiffness * st.deflection**2
    return e


def static_equilibrium(model: Model):
    """Deflections under the mean torques with the mean mesh stiffness and no friction
    (the motor angle is the reference, phi_m = 0). Used as the initial state so the
    start-up transient is small. Returns q0 (18,)."""
    import jax

    from .stiffness import MeanStiffness

    lin = model._replace(gearbox=with_mesh_stiffness(model.gearbox, MeanStiffness()))
    zeros = jnp.zeros(N_DOF)

    def f(q):
        return generalized_forces(lin, 0.0, q, zeros, 0.0, NoFriction())

    K = -jax.jacfwd(f)(zeros)
    f0 = f(zeros)
    q_red = jnp.linalg.solve(K[1:, 1:], f0[1:])
    return jnp.concatenate([jnp.zeros(1), q_red])


def max_natural_frequency(model: Model):
    """The highest natural frequency (rad/s) of the linear model (mean mesh stiffness, no
    friction, no damping): the square root of the largest eigenvalue of `M^-1/2 K M^-1/2`.
    A fixed-step RK4 is stable for `dt omega_max < 2 sqrt(2)`; `simulate` reports a step
    beyond it as divergence, since the contact law can keep an unstable integration bounded."""
    import jax

    from .stiffness import MeanStiffness

    lin = model._replace(gearbox=with_mesh_stiffness(model.gearbox, MeanStiffness()))
    zeros = jnp.zeros(N_DOF)
    K = -jax.jacfwd(lambda q: generalized_forces(lin, 0.0, q, zeros, 0.0, NoFriction()))(zeros)
    s = 1.0 / jnp.sqrt(model.mass)
    A = s[:, None] * K * s[None, :]
    return jnp.sqrt(jnp.maximum(jnp.max(jnp.linalg.eigvalsh(0.5 * (A + A.T))), 0.0))


def initial_state(model: Model, n_points: int = 32):
    """Start state (37,) on the mean of the loaded steady state: the static equilibrium
    (mean mesh stiffness) under the mean torques *including the mean friction loads*,
    with the PI integral preset to supply the friction losses.

    The friction-free `static_equilibrium` leaves the drive to find the loss torque
    through its 2 Hz speed controller, a transient of ~0.04 rad and ~0.3 s that shifts the
    speed and smears the mesh lines; starting here removes most of it (benchmarks/README).
    Mean friction loads: each stage's friction force and torques averaged over one of
    its mesh periods (`n_points` instants) at the nominal speeds and the static force.
    """
    import jax

    from .stiffness import MeanStiffness

    q0 = static_equilibrium(model)
    if isinstance(model.gearbox.friction, NoFriction):
        return jnp.concatenate([q0, jnp.zeros(N_DOF + 1)])
    lin = model._replace(gearbox=with_mesh_stiffness(model.gearbox, MeanStiffness()))
    zeros = jnp.zeros(N_DOF)
    f_fr = jnp.zeros(N_DOF)
    for j in range(2):
        g = model.geoms[j]
        ip = ROT["p1"] if j == 0 else ROT["p2"]
        period = g.p_bt / (g.r_bp * model.omega_nom[ip])

        def fr_only(t, j=j):
            st = stage_state(lin, j, t, q0, zeros)
            return mesh_forces(model, j, st._replace(force=jnp.zeros(())))

        f_fr = f_fr + jnp.mean(jax.vmap(fr_only)(jnp.arange(n_points) * period / n_points), axis=0)

    def f(q):
        return generalized_forces(lin, 0.0, q, zeros, 0.0, NoFriction())

    K = -jax.jacfwd(f)(zeros)
    rhs = f(zeros) + f_fr
    # unknowns q[1:] and the speed-error integral e (motor torque k_i e); phi_m = 0 is the reference
    A = jnp.concatenate([K[:, 1:], -model.k_i * jnp.eye(N_DOF)[:, :1]], axis=1)
    x = jnp.linalg.solve(A, rhs)
    return jnp.concatenate([jnp.zeros(1), x[:-1], jnp.zeros(N_DOF), x[-1:]])


def mean_friction_coefficient(gearbox, op, n_points: int = 64):
    """Mean EHL friction coefficient, the thesis's constant-friction value (5.11.2: "the
    constant friction coefficient is defined as the mean value of EHL").

    |mu| of `XuKahramanEHL` at the Gauss points of the loaded contact lines, weighted by
    contact length, over one mesh period of each stage (`n_points` instants), at the
    nominal speeds, the static mean mesh force and the oil temperature of `op`.
    **Returns:** `(mean over both stages, (stage 1 mean, stage 2 mean))`.
    """
    import jax

    from .friction import XuKahramanEHL, contact_kinematics, xu_kahraman_mu
    from .stiffness import MeanStiffness

    model = build_model(gearbox, op)
    q0 = static_equilibrium(model)
    lin = model._replace(gearbox=with_mesh_stiffness(gearbox, MeanStiffness()))
    ehl = XuKahramanEHL()
    sums = []
    for j in range(2):
        s, g = gearbox.stages[j], model.geoms[j]
        ip, ig = (ROT["p1"], ROT["g1"]) if j == 0 else (ROT["p2"], ROT["g2"])
        F_n = stage_state(lin, j, 0.0, q0, jnp.zeros(N_DOF), NoFriction()).force / jnp.cos(g.beta_b)

        def at(s_along, s=s, g=g, j=j, ip=ip, ig=ig, F_n=F_n):
            DL = pair_positions(s_along, g.p_bt, s.n_pairs, s.mesh_phase)
            keep = stage_keep(s, g, s_along, DL)
            segs = flank_segments(DL, g, s.wear_depth, s.spur, s.b, s.wear_depth_gear, keep)
            length = jnp.concatenate([sg.length for sg in segs])
            u = jnp.concatenate([sg.u for sg in segs])
            w = F_n / jnp.maximum(jnp.sum(length), 1e-9)
            kin = contact_kinematics(u, g, model.omega_nom[ip], model.omega_nom[ig], w, model.e_eff[j])
            mu = xu_kahraman_mu(kin.p_hertz, kin.srr, kin.v_e, model.eta0, kin.radius, effective_roughness(s, g))
            q = length[:, None] * segs[0].weight[None, :]
            return jnp.sum(jnp.abs(mu) * jnp.tanh(jnp.abs(kin.v_s) / ehl.v_eps) * q), jnp.sum(q)

        num, den = jax.vmap(at)(jnp.arange(n_points) * g.p_bt / n_points)
        sums.append((jnp.sum(num), jnp.sum(den)))
    per_stage = tuple(n / d for n, d in sums)
    return sum(n for n, _ in sums) / sum(d for _, d in sums), per_stage


def friction_model(name: str, gearbox=None, op=None, *, mu=None, v_eps: float = 0.01, mixed=None):
    """The friction model called `name` (the one factory of gearjax): "none", "constant"
    (Coulomb with coefficient `mu`; when `mu` is None, the mean EHL coefficient of
    `gearbox` at `op`, `mean_friction_coefficient`, as the thesis does in 5.11.2), "ehl"
    (`XuKahramanEHL`) or "mixed" (`MixedEHL`, with the keyword arguments in the dict
    `mixed`: `boundary_mu`, `starvation`, `starvation_exponent`). `v_eps` (m/s) smooths
    the sign of the sliding speed."""
    from .friction import ConstantFriction, MixedEHL, XuKahramanEHL

    if name == "none":
        return NoFriction(v_eps=v_eps)
    if name == "constant":
        if mu is None:
            if gearbox is None or op is None:
                raise ValueError("friction 'constant' needs mu, or a gearbox and operating point for the mean EHL value")
            mu = float(mean_friction_coefficient(gearbox, op)[0])
        return ConstantFriction(mu=mu, v_eps=v_eps)
    if name == "ehl":
        return XuKahramanEHL(v_eps=v_eps)
    if name == "mixed":
        return MixedEHL(v_eps=v_eps, **({} if mixed is None else mixed))
    raise ValueError(f"friction model = {name!r} is not known; choose 'none', 'constant', 'ehl' or 'mixed'")


def with_mesh_stiffness(gearbox, stiffness_model):
    """`gearbox` with its mesh-stiffness model replaced (e.g. `MeanStiffness()` for the
    linear model)."""
    import equinox as eqx

    return eqx.tree_at(lambda g: g.mesh_stiffness, gearbox, stiffness_model)


__all__ = ["Model", "Layout", "FORMS", "vector_field_by_stage", "build_model", "build_layout", "generalized_forces", "generalized_forces_by_stage", "vector_field", "total_energy",
           "static_equilibrium", "initial_state", "inlet_oil", "max_natural_frequency", "stage_state", "contact_share", "contact_forces", "uses_errors", "mesh_forces", "mean_friction_coefficient",
           "friction_model", "with_mesh_stiffness",
           "N_STATE", "N_DOF"]
