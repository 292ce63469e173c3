"""Parameter pytrees of the two-stage helical gearbox (SI units throughout).

Floats are pytree leaves, so `jax.grad` and `jax.vmap` see them; integers that fix
shapes (tooth numbers, pairs tracked) and model choices are static. Choose what to
differentiate or sweep by partitioning the pytree (`eqx.partition`) or replacing leaves
(`eqx.tree_at`).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .. import _validation as V
from .friction import AbstractFrictionModel, Oil, XuKahramanEHL
from .geometry import array_namespace, check_geometry, stage_geometry
from .stiffness import AbstractMeshStiffness, ContactLineStiffness

DOF_NAMES = (
    "theta_m", "theta_p1", "theta_g1", "theta_p2", "theta_g2", "theta_L",
    "x_p1", "y_p1", "z_p1", "x_g1", "y_g1", "z_g1",
    "x_p2", "y_p2", "z_p2", "x_g2", "y_g2", "z_g2",
)
TRANSLATION_NAMES = DOF_NAMES[6:]


def _tool(h_a0, rho_a0, alpha_n, name):
    """The basic rack that cut the gears, checked: its tip rounding must fit its tip."""
    for nm, v, lo, hi in (("tool_addendum", h_a0, 0.5, 3.0), ("tool_tip_radius", rho_a0, 0.0, 1.0)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not lo <= float(v) <= hi:
            raise ValueError(f"{name}.{nm} = {v!r}: must be a number from {lo:g} to {hi:g} (times the normal module)")
    if V.is_concrete(alpha_n):
        a = float(alpha_n)
        # centre of the rounding at x >= 0: pi/4 - (h_a0 - rho (1 - sin a)) tan a - rho cos a >= 0
        rho_max = (math.pi / 4 - h_a0 * math.tan(a)) / (math.cos(a) - (1 - math.sin(a)) * math.tan(a))
        if rho_a0 > rho_max:
            raise ValueError(f"{name}.tool_tip_radius = {rho_a0:g}: the tip rounding does not fit the tip of a tool with "
                             f"addendum {h_a0:g} at {math.degrees(a):g} deg; allowed up to {max(rho_max, 0):.4g}")
    return float(h_a0), float(rho_a0)


class GearStage(eqx.Module):
    """One helical (or spur) gear stage: geometry, masses and mesh parameters.

    **Arguments** (SI): `z_p`, `z_g` tooth numbers (static); `m_n` normal module (m);
    `alpha_n` normal pressure angle (rad); `beta` helix angle (rad, 0 = spur); `b` face
    width (m); `x_p`, `x_g` profile-shift coefficients; `h_a` addendum coefficient;
    `tool_addendum`, `tool_tip_radius` the basic rack that cut both gears, as multiples of
    the module (static; default 1.25 and 0.25, ISO 53 profile C, the profile of standard
    hobs: it sets the root circle and the fillet, docs/model/geometry.md);
    `r_a_p`, `r_a_g` explicit tip radii (m) or None; `hand` +1 when the pinion is right
    handed, -1 left handed (static; flips the axial force only); `mass_p`, `mass_g` (kg);
    `inertia_p`, `inertia_g` (kg m^2; default solid disks `m r^2/2` at the reference
    radius); `stiffness_density` k_l (N/m^2 per unit contact-line length);
    `damping_ratio` mesh damping ratio xi; `wear_depth` uniform wear depth delta of the
    pinion (m; removes the first delta of the path of contact), `wear_depth_gear` of the
    gear (m; removes the last delta_g); `roughness_wear_gain` g in `S = S0 (1 + g r_delta)`
    (`faults.effective_roughness`; default 10, ASSUMED); `breakage` a
    `faults.ToothBreakage` or None;
    `mesh_phase` transverse offset phi_0 of pair 1 (m); `young_modulus` (Pa),
    `poisson_ratio`; `roughness` composite rms surface roughness S (m);
    `bore_radius_p`, `bore_radius_g` (m, for the fillet-foundation estimator; default 0.3 of
    the reference radius when no shaft diameter is given);
    `errors_p`, `errors_g` manufacturing errors and tooth-to-tooth variation of the pinion
    and the gear (`errors.GearErrors`, or None: an exact gear);
    `n_pairs` pairs tracked (static, default ceil(eps_gamma)).
    """

    z_p: int = eqx.field(static=True)
    z_g: int = eqx.field(static=True)
    m_n: float
    alpha_n: float
    beta: float
    b: float
    x_p: float
    x_g: float
    h_a: float
    tool_addendum: float = eqx.field(static=True)
    tool_tip_radius: float = eqx.field(static=True)
    r_a_p: float | None
    r_a_g: float | None
    mass_p: float
    mass_g: float
    inertia_p: float
    inertia_g: float
    stiffness_density: float
    damping_ratio: float
    wear_depth: float
    wear_depth_gear: float
    roughness_wear_gain: float
    breakage: object
    mesh_phase: float
    young_modulus: float
    poisson_ratio: float
    roughness: float
    bore_radius_p: float
    bore_radius_g: float
    errors_p: object
    errors_g: object
    hand: int = eqx.field(static=True)
    spur: bool = eqx.field(static=True)
    n_pairs: int = eqx.field(static=True)

    def __init__(self, z_p, z_g, m_n, beta, b, mass_p, mass_g, *, alpha_n=math.radians(20.0),
                 x_p=0.0, x_g=0.0, h_a=1.0, tool_addendum=1.25, tool_tip_radius=0.25, r_a_p=None, r_a_g=None, inertia_p=None, inertia_g=None,
                 stiffness_density=1.1e10, damping_ratio=0.05, wear_depth=0.0, wear_depth_gear=0.0,
                 roughness_wear_gain=10.0, breakage=None, mesh_phase=0.0,
                 young_modulus=206e9, poisson_ratio=0.3, roughness=0.07e-6, bore_radius_p=None,
                 bore_radius_g=None, errors_p=None, errors_g=None, hand=1, n_pairs=None, name="stage"):
        for nm, z in (("z_p", z_p), ("z_g", z_g)):
            if not isinstance(z, (int, np.integer)) or isinstance(z, bool):
                raise ValueError(f"{name}.{nm} = {z!r}: tooth numbers must be integers")
            if z < 5:
                raise ValueError(f"{name}.{nm} = {z}: tooth numbers below 5 are not allowed")
        if hand not in (1, -1):
            raise ValueError(f"{name}.hand = {hand!r}: must be +1 (pinion right-handed) or -1 (left-handed)")
        self.z_p, self.z_g, self.hand = int(z_p), int(z_g), int(hand)
        self.m_n, self.alpha_n, self.beta, self.b = m_n, alpha_n, beta, b
        self.x_p, self.x_g, self.h_a, self.r_a_p, self.r_a_g = x_p, x_g, h_a, r_a_p, r_a_g
        self.mass_p, self.mass_g = mass_p, mass_g
        self.tool_addendum, self.tool_tip_radius = _tool(tool_addendum, tool_tip_radius, alpha_n, name)
        concrete = V.is_concrete(m_n, beta, mass_p, mass_g, b)
        if concrete:
            V.positive(f"{name}.m_n", m_n, "m")
            V.positive(f"{name}.b", b, "m")
            V.positive(f"{name}.mass_p", mass_p, "kg")
            V.positive(f"{name}.mass_g", mass_g, "kg")
            V.in_range(f"{name}.beta", beta, 0.0, math.radians(45.0), "rad")
            V.in_range(f"{name}.alpha_n", alpha_n, math.radians(10.0), math.radians(35.0), "rad")
            V.positive(f"{name}.stiffness_density", stiffness_density, "N/m^2")
            V.in_range(f"{name}.damping_ratio", damping_ratio, 0.0, 1.0)
            V.in_range(f"{name}.wear_depth", wear_depth, 0.0, 1.0, "m")
            V.in_range(f"{name}.wear_depth_gear", wear_depth_gear, 0.0, 1.0, "m")
            V.in_range(f"{name}.roughness_wear_gain", roughness_wear_gain, 0.0, 1e3)
            V.finite(f"{name}.x_p", x_p)
            V.finite(f"{name}.x_g", x_g)
            V.positive(f"{name}.h_a", h_a)
            V.positive(f"{name}.young_modulus", young_modulus, "Pa")
            V.in_range(f"{name}.poisson_ratio", poisson_ratio, 0.0, 0.5, hi_open=True)
            V.in_range(f"{name}.roughness", roughness, 0.0, 1e-5, "m")
            for nm, r in (("r_a_p", r_a_p), ("r_a_g", r_a_g)):
                if r is not None:
                    V.positive(f"{name}.{nm}", r, "m")
        self.spur = bool(concrete and float(beta) == 0.0)
        xp = array_namespace(m_n, beta)  # NumPy for concrete values: no program per operation
        r_p = z_p * m_n / (2 * xp.cos(beta))
        r_g = z_g * m_n / (2 * xp.cos(beta))
        self.inertia_p = 0.5 * mass_p * r_p**2 if inertia_p is None else inertia_p
        self.inertia_g = 0.5 * mass_g * r_g**2 if inertia_g is None else inertia_g
        if concrete:
            V.positive(f"{name}.inertia_p", self.inertia_p, "kg m^2")
            V.positive(f"{name}.inertia_g", self.inertia_g, "kg m^2")
        self.stiffness_density, self.damping_ratio = stiffness_density, damping_ratio
        from .faults import ToothBreakage, check_breakage_tooth

        if breakage is not None and not isinstance(breakage, ToothBreakage):
            raise ValueError(f"{name}.breakage = {breakage!r} must be a gearjax.model.faults.ToothBreakage or None")
        if breakage is not None:
            check_breakage_tooth(breakage, z_p, z_g, name)
        self.wear_depth, self.wear_depth_gear, self.mesh_phase = wear_depth, wear_depth_gear, mesh_phase
        self.roughness_wear_gain, self.breakage = roughness_wear_gain, breakage
        self.young_modulus, self.poisson_ratio, self.roughness = young_modulus, poisson_ratio, roughness
        self.bore_radius_p = 0.3 * r_p if bore_radius_p is None else bore_radius_p
        self.bore_radius_g = 0.3 * r_g if bore_radius_g is None else bore_radius_g
        from .errors import GearErrors

        for nm, e, z in (("errors_p", errors_p, z_p), ("errors_g", errors_g, z_g)):
            if e is not None and not isinstance(e, GearErrors):
                raise ValueError(f"{name}.{nm} = {e!r} must be a gearjax.model.errors.GearErrors or None")
            if e is not None and e.z != z:
                raise ValueError(f"{name}.{nm} has {e.z} teeth: the {'pinion' if nm == 'errors_p' else 'gear'} has z = {z}")
        self.errors_p, self.errors_g = errors_p, errors_g
        geom = stage_geometry(self) if concrete else None
        if n_pairs is None:
            n_pairs = int(math.ceil(float(geom.eps_g) - 1e-9)) if concrete else None
            if n_pairs is None:
                raise ValueError(f"{name}.n_pairs must be given when the geometry is traced")
        self.n_pairs = int(n_pairs)
        if concrete:
            check_geometry(geom, self.n_pairs, name, stage=self)
            if V.is_concrete(wear_depth_gear) and float(wear_depth) + float(wear_depth_gear) >= float(geom.L_CD):
                raise ValueError(f"{name}.wear_depth + wear_depth_gear = {(float(wear_depth) + float(wear_depth_gear)) * 1e6:.4g}"
                                 f" um must be below L_CD = {float(geom.L_CD) * 1e6:.4g} um")

    def geometry(self):
        """Derived geometry (`geometry.StageGeometry`)."""
        return stage_geometry(self)


class Bearing(eqx.Module):
    """Support of one gear body: stiffness (N/m) and damping (N s/m) in x (off line of
    action), y (line of action) and z (axial)."""

    stiffness: jnp.ndarray
    damping: jnp.ndarray

    def __init__(self, stiffness, damping, name="bearing"):
        if V.is_concrete(stiffness, damping):
            for nm, v in (("stiffness", stiffness), ("damping", damping)):
                a = np.asarray(v, dtype=float)
                if a.shape != (3,):
                    raise ValueError(f"{name}.{nm} = {v!r}: needs 3 values [x, y, z]")
                if not np.all(np.isfinite(a)) or np.any(a < 0) or (nm == "stiffness" and np.any(a <= 0)):
                    raise ValueError(f"{name}.{nm} = {v!r}: values must be finite and {'> 0' if nm == 'stiffness' else '>= 0'}")
        self.stiffness = jnp.asarray(stiffness, dtype=float)
        self.damping = jnp.asarray(damping, dtype=float)


class Shaft(eqx.Module):
    """Torsional shaft / coupling: stiffness (N m/rad) and damping (N m s/rad)."""

    stiffness: float
    damping: float

    def __check_init__(self):
        for nm in ("stiffness", "damping"):
            v = getattr(self, nm)
            if V.is_concrete(v):
                V.in_range(f"shaft.{nm}", v, 0.0, 1e12, "N m/rad" if nm == "stiffness" else "N m s/rad")


class Motor(eqx.Module):
    """Drive motor with a continuous PI speed controller (replaces thesis Eq 5.75).

    `M_m = T_L i + K_p e + K_i int(e)`, `e = w_ref - dtheta_m/dt`, `K_p = 2 zeta w_c J_eq`,
    `K_i = w_c^2 J_eq` with `J_eq` all inertias referred to the motor shaft and `i` the
    speed ratio output/input (torque feed-forward). **Arguments:** `inertia` (kg m^2),
    `bandwidth` w_c (rad/s; 0 disables the feedback), `zeta` controller damping.
    """

    inertia: float = 0.129
    bandwidth: float = 2 * math.pi * 2.0
    zeta: float = 1.0

    def __check_init__(self):
        if V.is_concrete(self.inertia, self.bandwidth, self.zeta):
            V.positive("motor.inertia", self.inertia, "kg m^2")
            # a negative bandwidth is an unstable drive, not a slow one
            V.in_range("motor.bandwidth", self.bandwidth, 0.0, 2 * math.pi * 1e3, "rad/s")
            V.positive("motor.zeta", self.zeta)


class Sensor(eqx.Module):
    """Linear sensor model: `signal = gain * sum_k weights_k a_k` over the accelerations
    a_k (m/s^2) of the 12 translational DOFs in `TRANSLATION_NAMES` order. The default
    is the line-of-action acceleration of pinion 1 (thesis 5.11.3)."""

    weights: jnp.ndarray
    gain: float = 1.0

    def __init__(self, weights=None, gain=1.0):
        if weights is None:
            weights = np.zeros(12)
            weights[TRANSLATION_NAMES.index("y_p1")] = 1.0
        if V.is_concrete(weights) and np.asarray(weights).shape != (12,):
            raise ValueError(f"sensor.weights has shape {np.asarray(weights).shape}: needs 12 values, one per translational DOF {TRANSLATION_NAMES}")
        if V.is_concrete(weights):
            V.finite("sensor.weights", weights)
            if not np.any(np.asarray(weights, dtype=float) != 0):
                raise ValueError("sensor.weights are all 0: the sensor would read nothing; give at least one DOF a "
                                 f"weight ({TRANSLATION_NAMES})")
        if V.is_concrete(gain):
            V.positive("sensor.gain", gain)
        self.weights = jnp.asarray(weights, dtype=float)
        self.gain = gain


class Churning(eqx.Module):
    """Churning of the oil by the stage-2 gear, which dips into the sump (thesis 7.2.1.2,
    Eq 7.1; docs/model/friction.md, "Churning"): a drag torque
    `C_ch = 1/2 rho omega^2 R_p^3 S_m C_m` opposing the gear's rotation, with rho the oil
    density, omega the gear's nominal speed, R_p its reference radius, S_m its submerged
    surface and C_m a dimensionless torque coefficient.

    **Arguments:** `depth` immersion depth of the gear below its tip circle (m, 0: no
    churning); `coefficient` C_m (-, 0: no churning). S_m is that of a disk of the tip
    radius r_a and the face width b immersed to `depth`: `r_a^2 (t - sin t) + r_a t b`
    with `t = 2 arccos(1 - depth / r_a)` (two faces and the rim; the teeth's own flanks are
    left out)."""

    depth: float = 0.0
    coefficient: float = 0.0

    def __check_init__(self):
        if V.is_concrete(self.depth, self.coefficient):
            V.in_range("churning.depth", self.depth, 0.0, 1.0, "m")
            V.in_range("churning.coefficient", self.coefficient, 0.0, 100.0)

    def submerged_area(self, r_a, b):
        """S_m (m^2) of a disk of radius `r_a` and width `b` (m) immersed to `depth`
        (at most its diameter)."""
        h = jnp.clip(jnp.asarray(self.depth, dtype=float), 0.0, 2.0 * r_a)
        wet = h > 0
        t = 2.0 * jnp.arccos(1.0 - jnp.where(wet, h, r_a) / r_a)  # double where: arccos' is infinite at 1
        return jnp.where(wet, r_a**2 * (t - jnp.sin(t)) + r_a * t * b, 0.0)

    def torque(self, gearbox, op):
        """The drag torque (N m, >= 0) on the stage-2 gear at the nominal speed of `op`.
        **Raises** `ValueError` where `depth` exceeds the gear's tip diameter."""
        st = gearbox.stages[1]
        g = st.geometry()
        if V.is_concrete(self.depth, g.r_ag) and float(self.depth) > 2.0 * float(g.r_ag):
            raise ValueError(f"churning.depth = {float(self.depth) * 1e3:g} mm is deeper than the stage-2 gear's tip "
                             f"diameter {2e3 * float(g.r_ag):.1f} mm")
        omega = op.speed * gearbox.speed_ratios()[4]
        rho = gearbox.oil.density15 * (1.0 - gearbox.oil.expansion * (op.oil_temperature - 288.15))
        return 0.5 * rho * omega**2 * g.r_g**3 * self.submerged_area(g.r_ag, st.b) * self.coefficient


class Gearbox(eqx.Module):
    """The 18-DOF two-stage gearbox (thesis Fig 5-12).

    `stages`: (stage 1, stage 2); `bearings`: supports of pinion 1, gear 1, pinion 2,
    gear 2; `shafts`: motor-pinion 1 (k1, c1), gear 1-pinion 2 (k2, c2), gear 2-load
    (k3, c3); `motor`; `load_inertia` (kg m^2); `oil`; `friction` model;
    `mesh_stiffness` model; `sensor`; `churning` (`Churning`, default none); `ranges`
    ((name, lo, hi), ...) the fit ranges of registry parameters in their human units
    (static; the gearbox file's `[ranges]` table, read by `gearjax.parameters.resolve`).
    """

    stages: tuple
    bearings: tuple
    shafts: tuple
    motor: Motor
    load_inertia: float
    oil: Oil
    friction: AbstractFrictionModel = XuKahramanEHL()
    mesh_stiffness: AbstractMeshStiffness = ContactLineStiffness()
    sensor: Sensor = eqx.field(default_factory=Sensor)  # a factory: no JAX array is made at import
    churning: Churning = Churning()
    ranges: tuple = eqx.field(static=True, default=())

    def __check_init__(self):
        if len(self.stages) != 2 or len(self.bearings) != 4 or len(self.shafts) != 3:
            raise ValueError(f"Gearbox needs 2 stages, 4 bearings and 3 shafts; got {len(self.stages)}, {len(self.bearings)}, {len(self.shafts)}")

    def speed_ratios(self):
        """Nominal speed of each of the 6 rotating bodies per unit input speed."""
        s1, s2 = self.stages
        r2 = s1.z_p / s1.z_g
        r3 = r2 * s2.z_p / s2.z_g
        return np.array([1.0, 1.0, r2, r2, r3, r3])


class OperatingPoint(eqx.Module):
    """Operating point: `speed` input-shaft speed (rad/s), `load_torque` T_L on the load
    (output) shaft (N m), `oil_temperature` (K)."""

    speed: float
    load_torque: float
    oil_temperature: float

    @classmethod
    def from_human(cls, speed_rpm=1485.0, load_nm=316.0, oil_temp_c=60.0):
        """Build from rpm, N m and degC, validated against the bounds of the parameter
        registry (`gearjax.parameters`)."""
        from ..parameters import get

        for name, v in (("speed_rpm", speed_rpm), ("load_nm", load_nm), ("oil_temp_c", oil_temp_c)):
            get(name).check(v)
        return cls(speed=speed_rpm * 2 * math.pi / 60.0, load_torque=float(load_nm),
                   oil_temperature=oil_temp_c + 273.15)
