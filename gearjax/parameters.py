"""The parameter registry: every quantity a user can set, named once.

Each `Parameter` has one name, one human unit and one physical bound, and says where it
lives: its key in the gearbox file (`section`, `key`), and for a quantity that can be
traced (differentiated, vmapped, swept, fitted) how to read and set it in the
`(Gearbox, OperatingPoint)` pytrees and which transform a fit uses. The gearbox file
(`gearjax.files.gearbox_file`), the command line (`--set NAME=VALUE`, `sweep --grid`,
`calibrate --fit`), sweeps (`gearjax.workflows.sweep`) and calibration
(`gearjax.workflows.calibrate`) all read this table, so a name means the same thing, in
the same unit and within the same bounds, everywhere.

Names. A quantity of one gear stage is written in the stage's `[[stage]]` table of the
gearbox file under `key`; elsewhere it is `key_1` (stage 1) or `key_2` (stage 2), and the
bare `key` sets **both stages to one value** (for example `mesh_damping_ratio`). Other
quantities have one name, which is their file key with the section in front where two
sections share a key (`motor_inertia_kgm2`, `load_inertia_kgm2`). Units are in the names
as in the file (`_mm`, `_um`, `_rpm`, `_nm`, `_c`, ...).

Values are in human units at this edge (`Parameter.unit`) and in SI inside the pytrees;
`Parameter.apply` converts once. `apply` is traceable: under `jax.jit`, `jax.grad` or
`jax.vmap` the value may be a tracer (bounds are then checked by the caller beforehand,
`Parameter.check`).

Fit transforms map the unconstrained coordinate `theta` of an optimiser to the value:
`"log"` (`v = exp(theta)`, positive), `"logit"` (`v = lo + (hi - lo) sigmoid(theta)` on
`fit_range`) and `"linear"` (`v = theta`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .model.stiffness import N_PER_MM_UM

#: the file's value kinds (`gearbox_file` checks them): int, num (finite number), pos (> 0),
#: str, hand ("LH"/"RH"), stiff (number > 0 or "iso"), list3, list4x3, weights, teeth (one
#: number per tooth of the gear)
KINDS = ("int", "num", "pos", "str", "bool", "hand", "stiff", "list3", "list4x3", "weights", "teeth")


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One registry entry (module docstring).

    `name`, `description`, `unit` (human; "-" for a pure number); `lo`, `hi`,
    `lo_open`, `hi_open` the physical bounds in that unit (None: not a number);
    `section`, `key` its place in the gearbox file (None: not in the file, e.g. a factor
    relative to the gearbox); `kind` the file's value kind (`KINDS`), `required` in the
    file, `default` when the file omits it (None: derived, see `description`);
    `stage` 1 or 2 for one stage, 0 for both (one value), None otherwise;
    `read(gearbox, op)` -> SI value and `write(gearbox, op, si)` -> `(gearbox, op)` for a
    traceable quantity (None: fixed when the gearbox is built, e.g. tooth numbers);
    `scale`, `offset`: `si = human * scale + offset`; `fit` the transform of a fit
    (None: not fitted, e.g. the operating point, which calibration targets fix);
    `fit_range` the interval of "logit"; `start_floor` the smallest start value of a fit
    (a bounded map has no slope at its bound); `determined_se` the standard error in the
    unconstrained coordinate under which a fit calls the parameter determined;
    `relative`: a factor on values of the gearbox as given (its value there is 1 by
    definition, and it has no file key); `plausible` (lo, hi) in the same unit, inside
    the bounds: outside it a value is possible but most likely in the wrong unit, and the
    gearbox file refuses it unless told `allow_implausible` (`implausible`);
    `geometry`: a macro-geometry value (module, helix angle, face width) that changes the
    contact ratio, so the number of tracked contact pairs (static) must cover every value
    it takes: a fit of it needs a range (`fit_range`, from the gearbox file's `[ranges]`
    table, `resolve`), and the file sizes the pairs for that range.
    """

    name: str
    description: str
    unit: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    section: str | None = None
    key: str | None = None
    kind: str = "num"
    required: bool = False
    default: object = None
    stage: int | None = None
    read: Callable | None = dataclasses.field(default=None, repr=False, compare=False)
    write: Callable | None = dataclasses.field(default=None, repr=False, compare=False)
    scale: float = 1.0
    offset: float = 0.0
    fit: str | None = None
    fit_range: tuple | None = None
    start_floor: float = 0.0
    determined_se: float = 0.5
    relative: bool = False
    plausible: tuple | None = None
    geometry: bool = False

    def implausible(self, value) -> str | None:
        """Why `value` (human) is implausible (`plausible`), or None."""
        if self.plausible is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        lo, hi = self.plausible
        if lo <= value <= hi:
            return None
        unit = "" if self.unit == "-" else f" {self.unit}"
        return (f"{self.key or self.name} = {value:g}{unit} is possible but implausible: expected {lo:g} to {hi:g}{unit} "
                f"({self.description}); is the unit right?")

    @property
    def traced(self) -> bool:
        """True when the quantity is a float leaf that sweeps and fits may set."""
        return self.write is not None

    @property
    def fittable(self) -> bool:
        return self.write is not None and self.fit is not None

    def bounds_text(self) -> str:
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"

    def check(self, value, where: str | None = None) -> np.ndarray:
        """Validate human value(s): finite and within the bounds. **Raises** `ValueError`
        naming the parameter (or `where`), the value, the allowed interval and the unit."""
        v = np.atleast_1d(np.asarray(value, dtype=float))
        if self.lo is None:
            return v
        bad = ~np.isfinite(v) | (v < self.lo) | (v > self.hi) | ((v == self.lo) & self.lo_open) | \
            ((v == self.hi) & self.hi_open)
        if bad.any():
            unit = "" if self.unit == "-" else f" {self.unit}"
            raise ValueError(f"{where or self.name} = {float(v[bad][0]):g}{unit} is not allowed: it must lie in "
                             f"{self.bounds_text()} ({self.description})")
        return v

    def value(self, gearbox, op):
        """The human value in `(gearbox, op)`."""
        if self.read is None:
            raise ValueError(f"{self.name} is fixed when the gearbox is built: read it from the gearbox file")
        return (self.read(gearbox, op) - self.offset) / self.scale

    def apply(self, gearbox, op, value):
        """`(gearbox, op)` with this parameter set to the human `value` (traceable)."""
        if self.write is None:
            raise ValueError(f"{self.name} is fixed when the gearbox is built (it sets array shapes or derived "
                             "geometry): change it in the gearbox file, or on the command line with --set")
        return self.write(gearbox, op, value * self.scale + self.offset)

    def _range(self) -> tuple:
        if self.fit_range is None:
            unit = "" if self.unit == "-" else f" {self.unit}"
            raise ValueError(f"{self.name} is fitted within a range, and none is given: add it to the gearbox file's "
                             f"[ranges] table, e.g. {self.name} = [lo, hi] ({self.description}, in{unit or ' its unit'})")
        return self.fit_range

    def to_value(self, theta):
        """Human value of the unconstrained coordinate `theta` (traceable)."""
        if self.fit == "log":
            return jnp.exp(theta)
        if self.fit == "logit":
            a, b = self._range()
            return a + (b - a) * jax.nn.sigmoid(theta)
        if self.fit == "linear":
            return theta
        raise ValueError(f"{self.name} is not fitted ({self.description}) (`gearjax parameters` marks the fittable ones)")

    def to_theta(self, value) -> float:
        """Unconstrained coordinate of the human `value`."""
        v = float(value)
        if self.fit == "log":
            return math.log(max(v, 1e-300))
        if self.fit == "logit":
            a, b = self._range()
            x = (min(max(v, a + 1e-6 * (b - a)), b - 1e-6 * (b - a)) - a) / (b - a)
            return math.log(x / (1.0 - x))
        if self.fit == "linear":
            return v
        raise ValueError(f"{self.name} is not fitted ({self.description}) (`gearjax parameters` marks the fittable ones)")


# ---------------------------------------------------------------------------- accessors
def _stage_leaf(field: str):
    def read(j):
        return lambda gb, op: getattr(gb.stages[j], field)

    def write(js):
        def w(gb, op, v):
            return eqx.tree_at(lambda g: tuple(getattr(g.stages[j], field) for j in js), gb, (v,) * len(js)), op
        return w

    return read, write


def _wear(field: str):
    """Wear ratio delta / L_CD (thesis Eq 6.1) of the pinion (`wear_depth`) or the gear."""
    def read(j):
        return lambda gb, op: getattr(gb.stages[j], field) / gb.stages[j].geometry().L_CD

    def write(js):
        def w(gb, op, v):
            depths = tuple(v * gb.stages[j].geometry().L_CD for j in js)
            return eqx.tree_at(lambda g: tuple(getattr(g.stages[j], field) for j in js), gb, depths), op
        return w

    return read, write


def _breakage():
    """Severity of the stage's tooth breakage. A stage without one gets the gearbox file's
    default breakage (rectangular, pinion, tooth 0) with this severity."""
    from .model.faults import ToothBreakage

    def read(j):
        def r(gb, op):
            br = gb.stages[j].breakage
            return 0.0 if br is None else br.severity
        return r

    def write(js):
        def w(gb, op, v):
            new = []
            for j in js:
                br = gb.stages[j].breakage
                new.append(ToothBreakage(v) if br is None else eqx.tree_at(lambda b: b.severity, br, v))
            return eqx.tree_at(lambda g: tuple(g.stages[j].breakage for j in js), gb, tuple(new),
                               is_leaf=lambda x: x is None), op
        return w

    return read, write


def _errors(gear: str, field: str, mean: bool = False):
    """A field of the `GearErrors` of the pinion or gear (`gearjax.model.errors`); a gear
    without errors reads 0 and gets exact-gear errors with this field set. `mean`: the
    mean over the teeth of a per-tooth field (`profile_slope`, `lead_slope`), set by moving
    every tooth's value by the same amount (each tooth keeps its departure from the mean)."""
    from .model.errors import GearErrors

    attr = "errors_p" if gear == "pinion" else "errors_g"

    def read(j):
        def r(gb, op):
            e = getattr(gb.stages[j], attr)
            return 0.0 if e is None else (jnp.mean(getattr(e, field)) if mean else getattr(e, field))
        return r

    def write(js):
        def w(gb, op, v):
            for j in js:
                st = gb.stages[j]
                e = getattr(st, attr)
                e = GearErrors(z=st.z_p if gear == "pinion" else st.z_g) if e is None else e
                a = getattr(e, field)
                e = e.replace(**{field: a - jnp.mean(a) + v if mean else v})
                gb = eqx.tree_at(lambda g: getattr(g.stages[j], attr), gb, e, is_leaf=lambda x: x is None)
            return gb, op
        return w

    return read, write


def _grade():
    """ISO 1328-1 quality grade of both gears of the stage: the errors of each gear drawn
    from its recorded stream (`GearErrors.seed`, 0 for an exact gear) at this grade
    (`errors.with_manufacturing_errors`; traceable, the draw scales as sqrt(2)^(grade-5))."""
    from .model.errors import GEARS, draw_gear_errors, with_gear_errors

    def read(j):
        def r(gb, op):
            e = gb.stages[j].errors_p
            return 0.0 if e is None else e.grade
        return r

    def write(js):
        def w(gb, op, v):
            for j in js:
                st = gb.stages[j]
                for gear, old in zip(GEARS, (st.errors_p, st.errors_g)):
                    e = draw_gear_errors(st, gear, v, 0 if old is None else old.seed, j)
                    if old is not None:
                        e = e.replace(wear=old.wear, wear_variation=old.wear_variation, wear_pattern=old.wear_pattern)
                    gb = with_gear_errors(gb, j + 1, gear, e)
            return gb, op
        return w

    return read, write


def _op_leaf(field: str) -> dict:
    def read(gb, op):
        return getattr(op, field)

    def write(gb, op, v):
        return gb, eqx.tree_at(lambda o: getattr(o, field), op, v)

    return dict(read=read, write=write)


def _gb_leaf(where: Callable) -> dict:
    def read(gb, op):
        return where(gb)

    def write(gb, op, v):
        return eqx.tree_at(where, gb, v), op

    return dict(read=read, write=write)


def _pressure_viscosity() -> dict:
    """The oil's pressure-viscosity coefficient: read at the oil temperature (the
    correlation where the gearbox gives none); written as the oil's own value."""
    def read(gb, op):
        return gb.oil.pressure_viscosity_at(op.oil_temperature)

    def write(gb, op, v):
        return eqx.tree_at(lambda g: g.oil.pressure_viscosity, gb, v, is_leaf=lambda x: x is None), op

    return dict(read=read, write=write)


def _mixed_leaf(field: str) -> dict:
    """A field of the `MixedEHL` friction model; an error names the model the gearbox has."""
    def check(gb):
        from .model.friction import MixedEHL

        if not isinstance(gb.friction, MixedEHL):
            raise ValueError(f"friction.{field} belongs to the 'mixed' friction model; this gearbox's friction is "
                             f"{type(gb.friction).__name__} (set [friction] model = \"mixed\")")

    def read(gb, op):
        check(gb)
        return getattr(gb.friction, field)

    def write(gb, op, v):
        check(gb)
        return eqx.tree_at(lambda g: getattr(g.friction, field), gb, v), op

    return dict(read=read, write=write)


def _bearing_scale() -> dict:
    def read(gb, op):
        return 1.0

    def write(gb, op, v):
        return eqx.tree_at(lambda g: tuple(b.stiffness for b in g.bearings), gb,
                           tuple(b.stiffness * v for b in gb.bearings)), op

    return dict(read=read, write=write)


# ---------------------------------------------------------------------------- the table
#: per-stage entries: key -> dict of Parameter fields, plus `acc` (the accessor pair factory)
_STAGE = {
    "teeth_pinion": dict(description="pinion tooth number", unit="-", kind="int", required=True, lo=5, hi=1000),
    "teeth_gear": dict(description="gear tooth number", unit="-", kind="int", required=True, lo=5, hi=1000),
    "normal_module_mm": dict(description="normal module", unit="mm", kind="pos", required=True, lo=0.05, hi=100.0, scale=1e-3,
                             plausible=(0.2, 50.0), acc=lambda: _stage_leaf("m_n"), fit="logit", geometry=True),
    "normal_pressure_angle_deg": dict(description="normal pressure angle", unit="deg", kind="pos", default=20.0,
                                      lo=10.0, hi=35.0),
    "helix_angle_deg": dict(description="helix angle (0: spur)", unit="deg", kind="num", required=True, lo=0.0,
                            hi=45.0, scale=math.pi / 180.0, acc=lambda: _stage_leaf("beta"), fit="logit", geometry=True),
    "face_width_mm": dict(description="face width", unit="mm", kind="pos", required=True, lo=0.1, hi=2000.0, scale=1e-3,
                          plausible=(1.0, 1500.0), acc=lambda: _stage_leaf("b"), fit="logit", geometry=True),
    "profile_shift_pinion": dict(description="pinion profile-shift coefficient", unit="-", default=0.0, lo=-2.0,
                                 hi=2.0),
    "profile_shift_gear": dict(description="gear profile-shift coefficient", unit="-", default=0.0, lo=-2.0, hi=2.0),
    "addendum_coefficient": dict(description="addendum coefficient h_a", unit="-", kind="pos", default=1.0, lo=0.1,
                                 hi=3.0),
    "tool_addendum_coefficient": dict(description="addendum of the basic rack (hob) that cut both gears, h_aP0 / m_n: "
                                      "sets the root circles", unit="-", kind="pos", default=1.25, lo=0.5, hi=3.0),
    "tool_tip_radius_coefficient": dict(description="tip rounding radius of that rack, rho_aP0 / m_n (ISO 53 profile "
                                        "A 0.38, C 0.25): sets the fillets and the undercut", unit="-", kind="num",
                                        default=0.25, lo=0.0, hi=1.0),
    "tip_radius_pinion_mm": dict(description="pinion tip radius (default from module, shift and h_a)", unit="mm",
                                 kind="pos", lo=0.1, hi=1e4, scale=1e-3),
    "tip_radius_gear_mm": dict(description="gear tip radius (default from module, shift and h_a)", unit="mm",
                               kind="pos", lo=0.1, hi=1e4, scale=1e-3),
    "pinion_hand": dict(description="hand of the pinion's helix, 'LH' or 'RH' (flips the axial force)", unit="-",
                        kind="hand", required=True),
    "mass_pinion_kg": dict(description="pinion mass", unit="kg", kind="pos", required=True, lo=1e-4, hi=1e5,
                           plausible=(0.005, 1e4)),
    "mass_gear_kg": dict(description="gear mass", unit="kg", kind="pos", required=True, lo=1e-4, hi=1e5,
                         plausible=(0.005, 1e4)),
    "inertia_pinion_kgm2": dict(description="pinion polar moment of inertia (default: solid disk m r^2/2 at the "
                                "reference radius)", unit="kg m^2", kind="pos", lo=0.0, hi=1e5, lo_open=True,
                                acc=lambda: _stage_leaf("inertia_p"), fit="log"),
    "inertia_gear_kgm2": dict(description="gear polar moment of inertia (default: solid disk m r^2/2 at the "
                              "reference radius)", unit="kg m^2", kind="pos", lo=0.0, hi=1e5, lo_open=True,
                              acc=lambda: _stage_leaf("inertia_g"), fit="log"),
    "shaft_diameter_pinion_mm": dict(description="pinion bore (shaft) diameter, for the fillet-foundation stiffness "
                                     "estimator (default 0.6 of the reference radius)", unit="mm", kind="pos",
                                     lo=0.1, hi=1e4, scale=1e-3),
    "shaft_diameter_gear_mm": dict(description="gear bore (shaft) diameter, for the fillet-foundation stiffness "
                                   "estimator (default 0.6 of the reference radius)", unit="mm", kind="pos", lo=0.1,
                                   hi=1e4, scale=1e-3),
    "stiffness_density_n_per_mm_um": dict(description="mesh stiffness per unit contact-line length k_l (the file "
                                          "also takes \"iso\": ISO 6336-1)", unit="N/(mm um)", kind="stiff",
                                          required=True, lo=0.0, hi=1e3, lo_open=True, scale=N_PER_MM_UM,
                                          acc=lambda: _stage_leaf("stiffness_density"), fit="log",
                                          plausible=(1.0, 100.0)),
    "mesh_damping_ratio": dict(description="mesh damping ratio xi, C = 2 xi sqrt(K m_e)", unit="-", default=0.05,
                               lo=0.0, hi=1.0, acc=lambda: _stage_leaf("damping_ratio"), fit="log"),
    "wear_ratio": dict(description="uniform pinion wear depth over the path of contact, delta / L_CD (removes the "
                       "start of the path of contact)", unit="-", default=0.0, lo=0.0, hi=1.0, hi_open=True,
                       acc=lambda: _wear("wear_depth"), fit="logit", fit_range=(0.0, 0.3), start_floor=0.01),
    "wear_ratio_gear": dict(description="uniform gear wear depth over the path of contact, delta_g / L_CD (removes "
                            "the end of the path of contact)", unit="-", default=0.0, lo=0.0, hi=1.0, hi_open=True,
                            acc=lambda: _wear("wear_depth_gear"), fit="logit", fit_range=(0.0, 0.3),
                            start_floor=0.01),
    "roughness_wear_gain": dict(description="gain g of the worn roughness S = S0 (1 + g wear ratio)", unit="-",
                                default=10.0, lo=0.0, hi=1e3, acc=lambda: _stage_leaf("roughness_wear_gain"),
                                fit="log", start_floor=1e-3),
    "breakage_severity": dict(description="severity of one broken tooth, the fraction removed (0: healthy)",
                              unit="-", default=0.0, lo=0.0, hi=1.0, hi_open=True, acc=_breakage, fit="logit",
                              fit_range=(0.0, 0.95), start_floor=0.01),
    "breakage_mode": dict(description="shape of the broken part: 'rectangular', 'triangular' or 'slice'", unit="-",
                          kind="str", default="rectangular"),
    "breakage_gear": dict(description="which gear of the stage has the broken tooth: 'pinion' or 'gear'", unit="-",
                          kind="str", default="pinion"),
    "breakage_tooth": dict(description="index of the broken tooth, 0 = the tooth that enters mesh first", unit="-",
                           kind="int", default=0, lo=0, hi=10000),
    "mesh_phase_mm": dict(description="transverse offset of pair 1 at t = 0", unit="mm", default=0.0, lo=-1e3,
                          hi=1e3, scale=1e-3, acc=lambda: _stage_leaf("mesh_phase"), fit="linear"),
    "young_modulus_gpa": dict(description="Young's modulus of both gears", unit="GPa", kind="pos", default=206.0,
                              lo=1.0, hi=1e3, scale=1e9, acc=lambda: _stage_leaf("young_modulus"), fit="log",
                              plausible=(40.0, 700.0)),
    "poisson_ratio": dict(description="Poisson's ratio of both gears", unit="-", default=0.3, lo=0.0, hi=0.5,
                          hi_open=True, acc=lambda: _stage_leaf("poisson_ratio"), fit="logit", fit_range=(0.0, 0.5)),
    "roughness_um": dict(description="composite rms surface roughness S0 of the unworn flanks", unit="um",
                         default=0.07, lo=0.0, hi=10.0, scale=1e-6, acc=lambda: _stage_leaf("roughness"), fit="log",
                         start_floor=1e-4, plausible=(0.005, 5.0)),
    "pairs_tracked": dict(description="tooth pairs tracked (default ceil(eps_gamma))", unit="-", kind="int", lo=1,
                          hi=100),
    # manufacturing errors (gearjax.model.errors, docs/model/errors.md)
    "quality_grade": dict(description="ISO 1328-1:2013 quality grade: runout, pitch, profile and lead deviations of "
                          "both gears drawn within its tolerances (explicit error keys override the draw)", unit="-",
                          kind="num", lo=1.0, hi=11.0, acc=_grade),
    "error_seed": dict(description="random stream of the quality-grade draw and of the per-tooth wear variation",
                       unit="-", kind="int", default=0, lo=0, hi=2**31 - 1),
    "runout_pinion_um": dict(description="pinion toothing eccentricity e (half the radial runout F_r)", unit="um",
                             lo=0.0, hi=1000.0, scale=1e-6, acc=lambda: _errors("pinion", "runout"), fit="log",
                             start_floor=0.1),
    "runout_gear_um": dict(description="gear toothing eccentricity e (half the radial runout F_r)", unit="um", lo=0.0,
                           hi=1000.0, scale=1e-6, acc=lambda: _errors("gear", "runout"), fit="log", start_floor=0.1),
    "runout_phase_pinion_deg": dict(description="phase psi of the pinion runout, e cos(theta + psi) on the line of "
                                    "action", unit="deg", lo=-720.0, hi=720.0, scale=math.pi / 180,
                                    acc=lambda: _errors("pinion", "runout_phase"), fit="linear", determined_se=20.0),
    "runout_phase_gear_deg": dict(description="phase psi of the gear runout, e cos(theta + psi) on the line of action",
                                  unit="deg", lo=-720.0, hi=720.0, scale=math.pi / 180,
                                  acc=lambda: _errors("gear", "runout_phase"), fit="linear", determined_se=20.0),
    "pitch_deviation_pinion_um": dict(description="single pitch deviation f_p of each pinion tooth (a list of z "
                                      "values, in order of engagement)", unit="um", kind="teeth", scale=1e-6),
    "pitch_deviation_gear_um": dict(description="single pitch deviation f_p of each gear tooth (a list of z values)",
                                    unit="um", kind="teeth", scale=1e-6),
    "profile_slope_pinion_um": dict(description="profile slope deviation f_Ha of each pinion tooth, material at the "
                                    "tip over the root end (a list of z values)", unit="um", kind="teeth", scale=1e-6),
    "profile_slope_gear_um": dict(description="profile slope deviation f_Ha of each gear tooth (a list of z values)",
                                  unit="um", kind="teeth", scale=1e-6),
    "lead_slope_pinion_um": dict(description="helix slope deviation f_Hb of each pinion tooth along the face (a list "
                                 "of z values)", unit="um", kind="teeth", scale=1e-6),
    "lead_slope_gear_um": dict(description="helix slope deviation f_Hb of each gear tooth (a list of z values)",
                               unit="um", kind="teeth", scale=1e-6),
    "profile_slope_mean_pinion_um": dict(description="mean profile slope deviation f_Ham of the pinion's teeth (sets "
                                         "the mean of profile_slope_pinion_um; each tooth keeps its departure from it)",
                                         unit="um", lo=-1000.0, hi=1000.0, scale=1e-6,
                                         acc=lambda: _errors("pinion", "profile_slope", True), fit="linear",
                                         determined_se=1.0),
    "profile_slope_mean_gear_um": dict(description="mean profile slope deviation f_Ham of the gear's teeth (sets the "
                                       "mean of profile_slope_gear_um)", unit="um", lo=-1000.0, hi=1000.0, scale=1e-6,
                                       acc=lambda: _errors("gear", "profile_slope", True), fit="linear",
                                       determined_se=1.0),
    "lead_slope_mean_pinion_um": dict(description="mean helix slope deviation f_Hbm of the pinion's teeth (sets the "
                                      "mean of lead_slope_pinion_um; each tooth keeps its departure from it)",
                                      unit="um", lo=-1000.0, hi=1000.0, scale=1e-6,
                                      acc=lambda: _errors("pinion", "lead_slope", True), fit="linear",
                                      determined_se=1.0),
    "lead_slope_mean_gear_um": dict(description="mean helix slope deviation f_Hbm of the gear's teeth (sets the mean "
                                    "of lead_slope_gear_um)", unit="um", lo=-1000.0, hi=1000.0, scale=1e-6,
                                    acc=lambda: _errors("gear", "lead_slope", True), fit="linear", determined_se=1.0),
    "wear_factor_pinion": dict(description="factor on the pinion wear depth of each tooth (a list of z values, "
                               "default 1)", unit="-", kind="teeth"),
    "wear_factor_gear": dict(description="factor on the gear wear depth of each tooth (a list of z values, default 1)",
                             unit="-", kind="teeth"),
    "wear_tooth_variation": dict(description="coefficient of variation of the pinion wear depth from tooth to tooth "
                                 "(lognormal, mean kept)", unit="-", default=0.0, lo=0.0, hi=2.0,
                                 acc=lambda: _errors("pinion", "wear_variation"), fit="logit", fit_range=(0.0, 1.0),
                                 start_floor=0.01),
    "wear_tooth_variation_gear": dict(description="coefficient of variation of the gear wear depth from tooth to "
                                      "tooth (lognormal, mean kept)", unit="-", default=0.0, lo=0.0, hi=2.0,
                                      acc=lambda: _errors("gear", "wear_variation"), fit="logit",
                                      fit_range=(0.0, 1.0), start_floor=0.01),
}


def _entries() -> dict:
    out = {}
    for key, spec in _STAGE.items():
        spec = dict(spec)
        acc = spec.pop("acc", None)
        for stage in (1, 2, 0):
            name = key if stage == 0 else f"{key}_{stage}"
            js = (0, 1) if stage == 0 else (stage - 1,)
            read = write = None
            if acc is not None:
                r, w = acc()
                read, write = r(js[0]), w(js)
            desc = spec["description"] + (", both stages (one value)" if stage == 0 else f", stage {stage}")
            out[name] = Parameter(name=name, **{**spec, "description": desc}, section="stage" if stage else None,
                                  key=key if stage else None, stage=stage, read=read, write=write)
    other = [
        Parameter("name", "name of the gearbox (for the record)", "-", section="", key="name", kind="str"),
        Parameter("allow_implausible", "accept values that are possible but implausible (a unit off by 1000 is the "
                  "usual cause; the error says which values), as the command line's --allow-implausible does",
                  "-", section="", key="allow_implausible", kind="bool", default=False),
        Parameter("torsional_stiffness_nm_per_rad", "torsional stiffness of the shafts [motor-pinion 1, gear 1-pinion 2,"
                  " gear 2-load]", "N m/rad", section="shafts", key="torsional_stiffness_nm_per_rad", kind="list3",
                  required=True),
        Parameter("torsional_damping_nms_per_rad", "torsional damping of the shafts [motor-pinion 1, gear 1-pinion 2, "
                  "gear 2-load]", "N m s/rad", section="shafts", key="torsional_damping_nms_per_rad", kind="list3",
                  required=True),
        Parameter("bearing_stiffness_n_per_m", "bearing stiffness [x, y, z] of pinion 1, gear 1, pinion 2, gear 2",
                  "N/m", section="bearings", key="stiffness_n_per_m", kind="list4x3", required=True),
        Parameter("bearing_damping_ns_per_m", "bearing damping [x, y, z] of pinion 1, gear 1, pinion 2, gear 2 "
                  "(default from bearing_damping_ratio)", "N s/m", section="bearings", key="damping_ns_per_m",
                  kind="list4x3"),
        Parameter("bearing_damping_ratio", "damping ratio of each body-on-bearing mode, c = 2 zeta sqrt(k m)", "-",
                  0.0, 1.0, section="bearings", key="damping_ratio", default=0.05),
        Parameter("bearing_stiffness_scale", "factor on every bearing stiffness of the gearbox (relative: 1 is the "
                  "gearbox as given; no file key)", "-", 0.0, 1e3, lo_open=True, **_bearing_scale(), fit="log",
                  relative=True),
        Parameter("motor_inertia_kgm2", "drive motor rotor inertia", "kg m^2", 0.0, 1e5, lo_open=True, section="motor",
                  key="inertia_kgm2", kind="pos", required=True, **_gb_leaf(lambda g: g.motor.inertia), fit="log",
                  plausible=(1e-5, 100.0)),
        Parameter("controller_bandwidth_hz", "bandwidth of the motor's PI speed controller (0: no feedback)", "Hz",
                  0.0, 1e3, section="motor", key="controller_bandwidth_hz", default=2.0, scale=2 * math.pi),
        Parameter("controller_damping", "damping ratio of the motor's PI speed controller", "-", 0.0, 10.0,
                  lo_open=True, section="motor", key="controller_damping", kind="pos", default=1.0),
        Parameter("load_inertia_kgm2", "load inertia on the output shaft", "kg m^2", 0.0, 1e5, lo_open=True,
                  section="load", key="inertia_kgm2", kind="pos", required=True,
                  **_gb_leaf(lambda g: g.load_inertia), fit="log", plausible=(1e-5, 1e3)),
        Parameter("oil_name", "name of the lubricant (for the record; default the grade's)", "-", section="oil",
                  key="name", kind="str"),
        Parameter("oil_grade", "a named oil grade that gives the two viscosities and the density (VG100EP, VG320EP, "
                  "VG650EP, VG1000EP: thesis Table 4-5); keys given beside it override its values; a sweep takes it as a "
                  "category of names", "-",
                  section="oil", key="grade", kind="str"),
        Parameter("oil_viscosity_40c_cst", "kinematic viscosity of the oil at 40 degC (needed unless a grade is given)", "cSt", 0.0, 1e5, lo_open=True,
                  section="oil", key="viscosity_40c_cst", kind="pos", required=False, scale=1e-6,
                  **_gb_leaf(lambda g: g.oil.nu40), fit="log", plausible=(1.0, 5000.0)),
        Parameter("oil_viscosity_100c_cst", "kinematic viscosity of the oil at 100 degC (below the 40 degC value)",
                  "cSt", 0.0, 1e5, lo_open=True, section="oil", key="viscosity_100c_cst", kind="pos", required=False,
                  scale=1e-6, **_gb_leaf(lambda g: g.oil.nu100), fit="log", plausible=(0.5, 500.0)),
        Parameter("oil_density_15c_kg_per_l", "oil density at 15 degC", "kg/l", 0.0, 10.0, lo_open=True,
                  section="oil", key="density_15c_kg_per_l", kind="pos", required=False, scale=1e3,
                  **_gb_leaf(lambda g: g.oil.density15), fit="log", plausible=(0.6, 1.5)),
        Parameter("oil_thermal_expansion_per_k", "volumetric thermal expansion coefficient of the oil", "1/K", 0.0,
                  1e-2, section="oil", key="thermal_expansion_per_k", default=6.5e-4,
                  **_gb_leaf(lambda g: g.oil.expansion)),
        Parameter("oil_pressure_viscosity_per_gpa", "Barus pressure-viscosity coefficient alpha of the oil (default "
                  "derived: the mineral-oil correlation from its viscosity at the oil temperature)", "1/GPa", 0.0,
                  200.0, lo_open=True, section="oil", key="pressure_viscosity_per_gpa", kind="pos", required=False,
                  scale=1e-9, **_pressure_viscosity(), fit="log", plausible=(5.0, 60.0)),
        Parameter("oil_water_ppm", "water dispersed in the oil, by volume; it raises the viscosity by Brinkman's "
                  "relation", "ppm", 0.0, 5e5, hi_open=True, section="oil", key="water_ppm", default=0.0, scale=1e-6,
                  **_gb_leaf(lambda g: g.oil.water), fit="log", start_floor=100.0, plausible=(0.0, 2e5)),
        Parameter("churning_depth_mm", "immersion depth of the stage-2 gear in the sump, below its tip circle (0: "
                  "no churning)", "mm", 0.0, 1000.0, section="oil", key="churning_depth_mm", default=0.0, scale=1e-3,
                  **_gb_leaf(lambda g: g.churning.depth), fit="log", start_floor=1.0),
        Parameter("churning_coefficient", "dimensionless torque coefficient C_m of the churning drag 1/2 rho "
                  "omega^2 R_p^3 S_m C_m (thesis Eq 7.1; 0: no churning)", "-", 0.0, 100.0, section="oil",
                  key="churning_coefficient", default=0.0, **_gb_leaf(lambda g: g.churning.coefficient), fit="log",
                  start_floor=0.01),
        Parameter("friction_model", "friction model: 'none', 'constant' (Coulomb, constant_mu), 'ehl' (Xu et al. "
                  "2007) or 'mixed' (Xu et al. where the film carries the load, boundary_mu where asperities touch)",
                  "-", section="friction", key="model", kind="str", default="ehl"),
        Parameter("boundary_mu", "friction coefficient of asperity contact in the 'mixed' model", "-", 0.0, 1.0,
                  section="friction", key="boundary_mu", default=0.1, **_mixed_leaf("boundary_mu"), fit="log"),
        Parameter("starvation", "starvation s of the 'mixed' model: fully flooded film over the oil layer the inlet "
                  "receives (0: fully flooded; the film shrinks by (1 + s^g)^(-1/g))", "-", 0.0, 1e6,
                  section="friction", key="starvation", default=0.0, **_mixed_leaf("starvation"), fit="log",
                  start_floor=0.01),
        Parameter("starvation_exponent", "exponent g of the starved-film relation of the 'mixed' model", "-", 1.0,
                  20.0, section="friction", key="starvation_exponent", default=2.0,
                  **_mixed_leaf("starvation_exponent")),
        Parameter("constant_mu", "friction coefficient of the 'constant' model", "-", 0.0, 1.0, section="friction",
                  key="constant_mu", default=0.04),
        Parameter("smoothing_speed_m_per_s", "sliding speed v_eps of the smoothed sign tanh(V_s / v_eps)", "m/s",
                  0.0, 10.0, lo_open=True, section="friction", key="smoothing_speed_m_per_s", kind="pos",
                  default=0.01),
        Parameter("sensor_weights", "weights of the translational accelerations in the sensor signal, a table keyed "
                  "by DOF name (default y_p1 = 1: line of action of pinion 1)", "-", section="sensor", key="weights",
                  kind="weights"),
        Parameter("sensor_gain", "gain of the sensor signal (transfer path)", "-", 0.0, 1e12, lo_open=True,
                  section="sensor", key="gain", default=1.0, **_gb_leaf(lambda g: g.sensor.gain), fit="log",
                  determined_se=3.0 * math.log(10.0) / 20.0),
        Parameter("speed_rpm", "input-shaft speed", "rpm", 0.0, 20000.0, lo_open=True, section="operating_point",
                  key="speed_rpm", kind="pos", default=1485.0, scale=2 * math.pi / 60, **_op_leaf("speed")),
        Parameter("load_nm", "load torque on the output shaft", "N m", 0.0, 1e5, section="operating_point",
                  key="load_nm", default=316.0, **_op_leaf("load_torque")),
        Parameter("oil_temp_c", "oil temperature", "degC", -30.0, 150.0, section="operating_point", key="oil_temp_c",
                  default=60.0, offset=273.15, **_op_leaf("oil_temperature")),
    ]
    for p in other:
        out[p.name] = p
    return out


REGISTRY: dict[str, Parameter] = _entries()


_TOOTH_FIELD = {"pitch_deviation": "pitch", "profile_slope": "profile_slope", "lead_slope": "lead_slope"}


def _tooth_entry(name: str) -> Parameter | None:
    """The entry of one tooth's value of a per-tooth list, `KEY_S[k]` (e.g.
    `pitch_deviation_pinion_um_2[3]`: single pitch deviation of tooth 3 of pinion 2, in
    um): traced, fitted linearly (give it a Gaussian prior of the grade's size,
    `errors.tooth_priors`), None when `name` is not of that form."""
    import re

    from .model.errors import GearErrors

    m = re.fullmatch(r"((pitch_deviation|profile_slope|lead_slope)_(pinion|gear)_um)_([12])\[(\d+)\]", name)
    if m is None:
        return None
    key, what, gear, stage, k = m.group(1), m.group(2), m.group(3), int(m.group(4)), int(m.group(5))
    field, attr, j = _TOOTH_FIELD[what], ("errors_p" if gear == "pinion" else "errors_g"), stage - 1

    def z_of(gb):
        st = gb.stages[j]
        z = st.z_p if gear == "pinion" else st.z_g
        if k >= z:
            raise ValueError(f"{name}: tooth {k} does not exist, the {gear} of stage {stage} has z = {z} (teeth 0 to "
                             f"{z - 1})")
        return z

    def read(gb, op):
        z_of(gb)
        e = getattr(gb.stages[j], attr)
        return 0.0 if e is None else getattr(e, field)[k]

    def write(gb, op, v):
        z = z_of(gb)
        e = getattr(gb.stages[j], attr)
        e = GearErrors(z=z) if e is None else e
        e = e.replace(**{field: getattr(e, field).at[k].set(v)})
        return eqx.tree_at(lambda g: getattr(g.stages[j], attr), gb, e, is_leaf=lambda x: x is None), op

    base = REGISTRY[f"{key}_{stage}"]
    return Parameter(name=name, description=f"{base.description.split(' (a list')[0]}, tooth {k}", unit="um",
                     lo=-1000.0, hi=1000.0, stage=stage, read=read, write=write, scale=1e-6, fit="linear",
                     determined_se=1.0)


def get(name: str) -> Parameter:
    """The registry entry `name`. **Raises** `ValueError` naming the closest known names.

    Besides the table's names, one tooth's value of a per-tooth list is `KEY_S[k]`, e.g.
    `pitch_deviation_pinion_um_2[3]` (`_tooth_entry`), so that a fit or a sweep can set it."""
    if name not in REGISTRY:
        entry = _tooth_entry(name)
        if entry is not None:
            return entry
        import difflib

        near = [n for n in REGISTRY if name and name in n][:8] or difflib.get_close_matches(name, REGISTRY, 6, 0.6)
        hint = f"; did you mean {', '.join(near)}?" if near else ""
        raise ValueError(f"unknown parameter {name!r}{hint} (`gearjax parameters` lists them all, with their units "
                         "and bounds)")
    return REGISTRY[name]


def traced() -> tuple:
    """Names of the parameters that sweeps may set (float leaves of the pytrees)."""
    return tuple(n for n, p in REGISTRY.items() if p.traced)


def fittable() -> tuple:
    """Names of the parameters that a calibration may fit."""
    return tuple(n for n, p in REGISTRY.items() if p.fittable)


def resolve(name: str, gearbox=None) -> Parameter:
    """The registry entry `name` with the fit range the gearbox gives it (the gearbox
    file's `[ranges]` table, `Gearbox.ranges`: the stage's own name, else the name for
    both stages), or `get(name)` when it gives none."""
    p = get(name)
    ranges = dict((n, (lo, hi)) for n, lo, hi in getattr(gearbox, "ranges", ()) or ())
    for n in (name, p.key if p.stage in (1, 2) and p.section == "stage" else None):
        if n in ranges:
            return dataclasses.replace(p, fit_range=ranges[n])
    return p


def fit_entries(names, gearbox) -> tuple:
    """The entries of the fitted `names`, each with the range the gearbox gives it
    (`resolve`); a macro-geometry value needs one, and the tracked contact pairs must
    hold both its ends (`check_geometry_values`). **Raises** `ValueError` naming it."""
    out = tuple(resolve(n, gearbox) for n in names)
    for p in out:
        if p.geometry:
            check_geometry_values(gearbox, p.name, p._range())
    return out


def check_geometry_values(gearbox, name: str, values) -> None:
    """Check that the gearbox, with the macro-geometry parameter `name` set to each of
    the human `values`, is a valid geometry whose contact pairs its static `n_pairs`
    covers. **Raises** `ValueError` naming the parameter, the value and what to change."""
    from .model.geometry import check_geometry

    p = get(name)
    if not p.geometry:
        return
    op = _dummy_op()
    for v in np.atleast_1d(np.asarray(values, dtype=float)):
        gb, _ = p.apply(gearbox, op, float(v))
        for j, st in enumerate(gb.stages):
            if p.stage not in (0, j + 1):
                continue
            try:
                check_geometry(st.geometry(), st.n_pairs, f"stage {j + 1}", stage=st)
            except ValueError as e:
                raise ValueError(f"{name} = {float(v):g} {p.unit}: {e}. Give the range of {name} in the gearbox file's "
                                 "[ranges] table: the file then tracks enough contact pairs for every value in it") from None


def _dummy_op():
    from .model.gearbox import OperatingPoint

    return OperatingPoint.from_human(1000.0, 1.0, 40.0)


def file_schema() -> dict:
    """`{section: {key: Parameter}}` of the gearbox file ("" is the top level, "stage" a
    `[[stage]]` table)."""
    out: dict = {}
    for p in REGISTRY.values():
        if p.key is not None and p.key not in out.get(p.section, {}):
            if p.section == "stage":  # one entry for both stages' tables, described without a stage
                p = dataclasses.replace(p, name=p.key, stage=None, description=_STAGE[p.key]["description"])
            out.setdefault(p.section, {})[p.key] = p
    return out


def apply(gearbox, op, values: dict):
    """`(gearbox, op)` with the human `values` {name: value} set (traceable)."""
    for n, v in values.items():
        gearbox, op = get(n).apply(gearbox, op, v)
    return gearbox, op


def filter_spec(gearbox, op, names) -> tuple:
    """Boolean pytree over `(gearbox, op)`, True at the leaves that the parameters `names`
    set: for `eqx.partition((gearbox, op), spec)`, so an optimiser or `jax.grad` sees only
    those leaves. Found by setting each parameter to another value and comparing leaves."""
    base = (gearbox, op)
    mask = jax.tree.map(lambda _: False, base)
    for n in names:
        p = get(n)
        v = float(p.value(gearbox, op))
        other = p.apply(gearbox, op, 0.5 * v + 1e-3)  # another value, inside the bounds
        if jax.tree.structure(other) != jax.tree.structure(base):
            raise ValueError(f"{n}: setting it adds leaves to this gearbox (a fault or manufacturing errors it does not "
                             "have yet), so they cannot be partitioned; give the gearbox the fault or the errors first "
                             "(e.g. gj.with_gear_errors, gj.with_manufacturing_errors, gj.with_breakage)")
        changed = jax.tree.map(lambda a, b: not np.array_equal(np.asarray(a), np.asarray(b)), base, other)
        mask = jax.tree.map(lambda m, c: m or c, mask, changed)
    return mask
