"""Gearbox files (TOML, human units at the edge) -> parameter pytrees in SI units.

Every key carries its unit in its name (`_mm`, `_deg`, `_kg`, `_kgm2`, `_n_per_m`,
`_gpa`, `_um`, `_hz`, `_rpm`, `_nm`, `_c`, ...). The keys, their units, defaults and
bounds are the parameter registry's (`gearjax.parameters`). Unknown keys, missing keys,
wrong types and out-of-range values raise `GearboxFileError` naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import equinox as eqx
import numpy as np

from .. import parameters
from ..model.dynamics import friction_model
from ..model.faults import ToothBreakage
from ..model.friction import OIL_GRADES, Oil, oil_grade
from ..model.gearbox import TRANSLATION_NAMES, Bearing, Churning, Gearbox, GearStage, Motor, OperatingPoint, Sensor, Shaft
from ..model.stiffness import iso6336_stiffness
from ..parameters import N_PER_MM_UM, file_schema


class GearboxFileError(ValueError):
    """A gearbox file is missing, malformed or holds an invalid value."""


REQUIRED_SECTIONS = ("shafts", "bearings", "motor", "load", "oil")
#: keys that earlier versions of the file format read, and what replaced them
RENAMED = {"wear_depth_um": "wear_ratio (delta / L_CD)", "wear_depth_gear_um": "wear_ratio_gear (delta_g / L_CD)",
           "breakage": "breakage_severity, breakage_mode, breakage_gear and breakage_tooth"}


def default_gearbox_path() -> Path:
    """Path of the embedded thesis gearbox file."""
    return Path(str(resources.files("gearjax") / "data" / "thesis_gearbox.toml"))


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_section(path, where, table, spec):
    if not isinstance(table, dict):
        raise GearboxFileError(f"{path}: [{where}] must be a table")
    for k in table:
        if k not in spec:
            hint = f" ({k} is now {RENAMED[k]})" if k in RENAMED else ""
            raise GearboxFileError(f"{path}: unknown key '{k}' in [{where}]{hint}; allowed keys: "
                                   f"{', '.join(sorted(spec))}")
    for k, par in spec.items():
        if k not in table:
            if par.required:
                raise GearboxFileError(f"{path}: missing key '{k}' in [{where}] ({par.description}, {par.unit})")
            continue
        v, kind, bad = table[k], par.kind, None
        if kind == "int" and (not isinstance(v, int) or isinstance(v, bool)):
            bad = "an integer"
        elif kind in ("num", "pos") and not _number(v):
            bad = "a finite number" + (f" in {par.unit}" if par.unit != "-" else "")
        elif kind == "pos" and v <= 0:
            bad = "a number > 0"
        elif kind == "str" and not isinstance(v, str):
            bad = "a string"
        elif kind == "bool" and not isinstance(v, bool):
            bad = "true or false"
        elif kind == "hand" and v not in ("LH", "RH"):
            bad = "'LH' or 'RH'"
        elif kind == "stiff" and not (v == "iso" or (_number(v) and v > 0)):
            bad = "a number > 0 (N/(mm um)) or \"iso\""
        elif kind == "list3" and not (isinstance(v, list) and len(v) == 3 and all(_number(x) and x >= 0 for x in v)):
            bad = "a list of 3 numbers >= 0"
        elif kind == "list4x3" and not (isinstance(v, list) and len(v) == 4 and all(
                isinstance(r, list) and len(r) == 3 and all(_number(x) and x >= 0 for x in r) for r in v)):
            bad = "a list of 4 lists [x, y, z] of numbers >= 0 (pinion 1, gear 1, pinion 2, gear 2)"
        elif kind == "teeth" and not (isinstance(v, list) and v and all(_number(x) for x in v)):
            bad = "a list of numbers, one per tooth of the gear"
        elif kind == "weights" and not (isinstance(v, dict) and all(n in TRANSLATION_NAMES and _number(x)
                                                                    for n, x in v.items())):
            bad = f"a table of weights keyed by DOF name ({', '.join(TRANSLATION_NAMES)})"
        if bad:
            raise GearboxFileError(f"{path}: [{where}] {k} = {v!r} is invalid: expected {bad} ({par.description})")
        if kind in ("int", "num", "pos") and par.lo is not None:
            try:
                par.check(v, k)
            except ValueError as e:
                raise GearboxFileError(f"{path}: [{where}] {e}") from None


def read_gearbox_file(path=None) -> dict:
    """The parsed contents of a gearbox file (default: the embedded thesis gearbox)."""
    path = Path(path) if path is not None else default_gearbox_path()
    if not path.is_file():
        raise GearboxFileError(f"{path}: gearbox file not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise GearboxFileError(f"{path}: not valid TOML: {e}") from None


def load_gearbox(path=None, values: dict | None = None, allow_implausible: bool = False
                 ) -> tuple[Gearbox, OperatingPoint]:
    """Load a gearbox file (default: the embedded thesis gearbox).

    `values` {name: human value} overrides what the file says (`set_values`; names and
    units of `gearjax.parameters`), as the command line's `--set NAME=VALUE` and its
    operating-point flags do; an error then names the file with the values set, e.g.
    `thesis_gearbox.toml (with speed_rpm = 0 set): [operating_point] speed_rpm = 0 is
    invalid: ...`, so that a value given there is not taken for one the file holds.
    `allow_implausible` accepts values that are possible but implausible (`plausibility`;
    CLI `--allow-implausible`; the file's own top-level `allow_implausible = true` does the
    same for that file). **Returns:** `(gearbox, operating_point)`; the operating
    point comes from the file's optional `[operating_point]` table (defaults 1485 rpm,
    316 N m, 60 degC).
    """
    path = Path(path) if path is not None else default_gearbox_path()
    data = read_gearbox_file(path)
    label = str(path)
    if values:
        data = set_values(data, values)
        label += f" (with {', '.join(f'{k} = {v!r}' for k, v in values.items())} set)"
    return gearbox_from_dict(data, label, allow_implausible)


# implied density m / (pi r_a^2 b) of a gear body (kg/m^3): a solid steel disc of the tip
# radius is 7850; bores and webs lower it, a pinion cut on its shaft raises it (thesis
# stage-2 pinion: 14,400); a mass in grams or tonnes misses this window by 1000
DENSITY_RANGE = (100.0, 1.0e5)


def plausibility(gearbox) -> list[str]:
    """Why the values of `gearbox` look wrong together though each is possible (empty:
    nothing): the density each gear's mass implies against its tip circle and face width,
    which a mass in grams, or a module or face width in the wrong unit, takes out of
    `DENSITY_RANGE`. (Single values out of their plausible range: `Parameter.plausible`.)"""
    out = []
    for j, st in enumerate(gearbox.stages):
        g = st.geometry()
        for gear, m, r_a in (("pinion", st.mass_p, g.r_ap), ("gear", st.mass_g, g.r_ag)):
            rho = float(m) / (math.pi * float(r_a) ** 2 * float(st.b))
            if not DENSITY_RANGE[0] <= rho <= DENSITY_RANGE[1]:
                out.append(f"stage {j + 1}: the {gear} mass {float(m):.4g} kg in a tip circle of radius "
                           f"{float(r_a) * 1e3:.4g} mm and a face width of {float(st.b) * 1e3:.4g} mm implies a density "
                           f"of {rho:.3g} kg/m^3 (steel 7850; allowed {DENSITY_RANGE[0]:g}-{DENSITY_RANGE[1]:g}): is a "
                           "unit off (grams for kg, or the module or face width)?")
    return out


def _implausible_values(data: dict, schema: dict) -> list[str]:
    """`Parameter.implausible` for every value of the file that has a plausible range."""
    out = []
    for sec, spec in schema.items():
        tables = [data] if sec == "" else data.get(sec, [])
        for i, table in enumerate(tables if isinstance(tables, list) else [tables]):
            where = "top level" if sec == "" else (f"stage {i + 1}" if sec == "stage" else sec)
            for key, par in spec.items():
                why = par.implausible(table.get(key)) if isinstance(table, dict) else None
                if why:
                    out.append(f"[{where}] {why}")
    return out


def gearbox_from_dict(data: dict, path: str = "<dict>", allow_implausible: bool = False
                      ) -> tuple[Gearbox, OperatingPoint]:
    """Build `(Gearbox, OperatingPoint)` from the parsed contents of a gearbox file (its
    keys, units, defaults and bounds: `gearjax.parameters.REGISTRY`); values that are
    possible but implausible (`plausibility`) are an error unless `allow_implausible` or
    the file's top-level `allow_implausible = true`."""
    schema = file_schema()
    top = schema[""]
    for k in data:
        if k not in top and k not in schema and k != "ranges":
            raise GearboxFileError(f"{path}: unknown top-level key '{k}'; allowed: "
                                   f"{', '.join(sorted([*top, *(s for s in schema if s), 'ranges']))}")
    ranges = _read_ranges(path, data.get("ranges", {}))
    _check_section(path, "top level", {k: v for k, v in data.items() if k in top}, top)
    stages_raw = data.get("stage")
    if not isinstance(stages_raw, list) or len(stages_raw) != 2:
        raise GearboxFileError(f"{path}: needs exactly two [[stage]] tables (stage 1 then stage 2)")
    for sec in REQUIRED_SECTIONS:
        if sec not in data:
            raise GearboxFileError(f"{path}: missing table [{sec}]")
    for sec, spec in schema.items():
        if sec not in ("", "stage") and sec in data:
            _check_section(path, sec, data[sec], spec)
    spec = schema["stage"]

    def val(table, key):  # human value or the registry's default
        return table.get(key, spec[key].default)

    stages = []
    for i, st in enumerate(stages_raw):
        where = f"stage {i + 1}"
        _check_section(path, where, st, spec)

        def si(key, st=st):  # SI value, None where the file leaves it to be derived
            v = val(st, key)
            return None if v is None else v * spec[key].scale

        kw = dict(
            alpha_n=math.radians(val(st, "normal_pressure_angle_deg")),
            x_p=float(val(st, "profile_shift_pinion")), x_g=float(val(st, "profile_shift_gear")),
            h_a=float(val(st, "addendum_coefficient")),
            tool_addendum=float(val(st, "tool_addendum_coefficient")),
            tool_tip_radius=float(val(st, "tool_tip_radius_coefficient")),
            r_a_p=si("tip_radius_pinion_mm"), r_a_g=si("tip_radius_gear_mm"),
            inertia_p=si("inertia_pinion_kgm2"), inertia_g=si("inertia_gear_kgm2"),
            damping_ratio=float(val(st, "mesh_damping_ratio")),
            roughness_wear_gain=float(val(st, "roughness_wear_gain")),
            mesh_phase=float(si("mesh_phase_mm")), young_modulus=float(si("young_modulus_gpa")),
            poisson_ratio=float(val(st, "poisson_ratio")), roughness=float(si("roughness_um")),
            bore_radius_p=None if "shaft_diameter_pinion_mm" not in st else si("shaft_diameter_pinion_mm") / 2,
            bore_radius_g=None if "shaft_diameter_gear_mm" not in st else si("shaft_diameter_gear_mm") / 2,
            hand=1 if st["pinion_hand"] == "RH" else -1, n_pairs=st.get("pairs_tracked"),
        )
        args = (st["teeth_pinion"], st["teeth_gear"], si("normal_module_mm"),
                math.radians(st["helix_angle_deg"]), si("face_width_mm"),
                float(st["mass_pinion_kg"]), float(st["mass_gear_kg"]))
        kw["n_pairs"] = _pairs_for_ranges(path, where, i + 1, args, kw, ranges)
        try:
            if any(k in st for k in ("breakage_severity", "breakage_mode", "breakage_gear", "breakage_tooth")):
                kw["breakage"] = ToothBreakage(float(val(st, "breakage_severity")), val(st, "breakage_mode"),
                                               val(st, "breakage_gear"), val(st, "breakage_tooth"))
            stage = GearStage(*args, stiffness_density=1.0e10, name=where, **kw)
            kl = st["stiffness_density_n_per_mm_um"]
            kl = float(iso6336_stiffness(stage)["k_l"]) if kl == "iso" else float(kl) * N_PER_MM_UM
            L_CD = float(stage.geometry().L_CD)
            stage = GearStage(*args, stiffness_density=kl, name=where, wear_depth=float(val(st, "wear_ratio")) * L_CD,
                              wear_depth_gear=float(val(st, "wear_ratio_gear")) * L_CD, **kw)
            stage = _with_file_errors(stage, st, val, i)
        except ValueError as e:
            raise GearboxFileError(f"{path}: [{where}] {e}") from None
        stages.append(stage)
    sh = data["shafts"]
    shafts = tuple(Shaft(float(k), float(c)) for k, c in zip(sh["torsional_stiffness_nm_per_rad"], sh["torsional_damping_nms_per_rad"]))
    br = data["bearings"]
    k_b = np.asarray(br["stiffness_n_per_m"], dtype=float)
    if np.any(k_b <= 0):
        raise GearboxFileError(f"{path}: [bearings] stiffness_n_per_m must be > 0 everywhere")
    if "damping_ns_per_m" in br and "damping_ratio" in br:
        raise GearboxFileError(f"{path}: [bearings] give damping_ns_per_m or damping_ratio, not both")
    if "damping_ns_per_m" in br:
        c_b = np.asarray(br["damping_ns_per_m"], dtype=float)
    else:
        zeta = float(br.get("damping_ratio", schema["bearings"]["damping_ratio"].default))
        masses = [stages[0].mass_p, stages[0].mass_g, stages[1].mass_p, stages[1].mass_g]
        c_b = np.array([2 * zeta * np.sqrt(k_b[i] * masses[i]) for i in range(4)])
    bearings = tuple(Bearing(k_b[i], c_b[i], name=f"bearing {i + 1}") for i in range(4))

    def sec(name, key):
        p = schema[name][key]
        v = data.get(name, {}).get(key, p.default)
        return v * p.scale + p.offset if isinstance(v, (int, float)) else v

    motor = Motor(inertia=float(sec("motor", "inertia_kgm2")), bandwidth=float(sec("motor", "controller_bandwidth_hz")),
                  zeta=float(sec("motor", "controller_damping")))
    oi = data.get("oil", {})
    keys = ("viscosity_40c_cst", "viscosity_100c_cst", "density_15c_kg_per_l")
    if "grade" in oi:
        try:
            base = oil_grade(oi["grade"])
        except ValueError as e:
            raise GearboxFileError(f"{path}: [oil] {e}") from None
        got = dict(zip(keys, (base.nu40, base.nu100, base.density15)))
    else:
        missing = [k for k in keys if k not in oi]
        if missing:
            raise GearboxFileError(f"{path}: [oil] needs a grade ({', '.join(OIL_GRADES)}) or all of {', '.join(keys)}; "
                                   f"missing {', '.join(missing)}")
        got = {}
    for k in keys:
        if k in oi:
            got[k] = sec("oil", k)
    alpha = sec("oil", "pressure_viscosity_per_gpa") if "pressure_viscosity_per_gpa" in oi else None
    oil = Oil(nu40=got[keys[0]], nu100=got[keys[1]], density15=got[keys[2]],
              expansion=float(sec("oil", "thermal_expansion_per_k")),
              pressure_viscosity=None if alpha is None else float(alpha), water=float(sec("oil", "water_ppm")))
    if oil.nu100 >= oil.nu40:
        raise GearboxFileError(f"{path}: [oil] viscosity_100c_cst = {oil.nu100 * 1e6:g} must be below "
                               f"viscosity_40c_cst = {oil.nu40 * 1e6:g}")
    try:
        friction = friction_model(sec("friction", "model"), mu=float(sec("friction", "constant_mu")),
                                  v_eps=float(sec("friction", "smoothing_speed_m_per_s")),
                                  mixed={k: float(sec("friction", k)) for k in ("boundary_mu", "starvation",
                                                                                "starvation_exponent")})
    except ValueError as e:
        raise GearboxFileError(f"{path}: [friction] {e}") from None
    se = data.get("sensor", {})
    weights = None
    if "weights" in se:
        weights = np.zeros(12)
        for n, w in se["weights"].items():
            weights[TRANSLATION_NAMES.index(n)] = w
    sensor = Sensor(weights, float(sec("sensor", "gain")))
    churning = Churning(depth=float(sec("oil", "churning_depth_mm")), coefficient=float(sec("oil", "churning_coefficient")))
    gearbox = Gearbox(stages=tuple(stages), bearings=bearings, shafts=shafts, motor=motor,
                      load_inertia=float(sec("load", "inertia_kgm2")), oil=oil, friction=friction, sensor=sensor,
                      churning=churning, ranges=tuple((n, lo, hi) for n, (lo, hi) in ranges.items()))
    for n, (lo, hi) in ranges.items():  # the file's own value must lie in its range
        p = parameters.get(n)
        names = [f"{n}_1", f"{n}_2"] if p.stage == 0 else [n]
        for m in names:
            q = parameters.get(m)
            if q.read is None:
                continue
            v = float(q.value(gearbox, OperatingPoint.from_human(1000.0, 1.0, 40.0)))
            if not lo - 1e-9 * abs(lo) <= v <= hi + 1e-9 * abs(hi):
                raise GearboxFileError(f"{path}: [ranges] {n} = [{lo:g}, {hi:g}] does not hold the file's value {m} = "
                                       f"{v:g} {q.unit}: the fit starts from the file's value")
    odd = _implausible_values(data, schema) + plausibility(gearbox)
    if odd and not (allow_implausible or data.get("allow_implausible", False)):
        raise GearboxFileError(f"{path}: implausible values: " + "; ".join(odd) + " If they are right, pass "
                               "--allow-implausible (Python: allow_implausible=True) or write allow_implausible = "
                               "true at the top of the gearbox file.")
    opd = {k: data.get("operating_point", {}).get(k, schema["operating_point"][k].default)
           for k in ("speed_rpm", "load_nm", "oil_temp_c")}
    try:
        op = OperatingPoint.from_human(opd["speed_rpm"], opd["load_nm"], opd["oil_temp_c"])
    except ValueError as e:
        raise GearboxFileError(f"{path}: [operating_point] {e}") from None
    return gearbox, op


# the macro-geometry values whose range sizes the tracked contact pairs, in GearStage's
# positional order (module, helix angle, face width): (key, position in args, to SI)
_GEOMETRY_ARGS = (("normal_module_mm", 2, 1e-3), ("helix_angle_deg", 3, math.pi / 180.0), ("face_width_mm", 4, 1e-3))


def _read_ranges(path, table) -> dict:
    """The `[ranges]` table: {registry name: (lo, hi)} in human units; the bounds of a fit
    of a bounded ("logit") parameter, e.g. an unknown helix angle."""
    if not isinstance(table, dict):
        raise GearboxFileError(f"{path}: [ranges] must be a table of NAME = [lo, hi]")
    out = {}
    for n, v in table.items():
        try:
            p = parameters.get(n)
        except ValueError as e:
            raise GearboxFileError(f"{path}: [ranges] {e}") from None
        if p.fit != "logit" or p.write is None:
            how = f"fitted on a {p.fit} scale and needs no range" if p.fit else "not fitted"
            raise GearboxFileError(f"{path}: [ranges] {n}: only parameters fitted within bounds take a range "
                                   f"(`gearjax parameters` marks them); {n} is {how}")
        if not (isinstance(v, list) and len(v) == 2 and all(_number(x) for x in v) and v[0] < v[1]):
            raise GearboxFileError(f"{path}: [ranges] {n} = {v!r} is invalid: expected [lo, hi] with lo < hi, in "
                                   f"{p.unit} ({p.description})")
        try:
            p.check(v, f"[ranges] {n}")
        except ValueError as e:
            raise GearboxFileError(f"{path}: {e}") from None
        if n.startswith("helix_angle_deg") and v[0] <= 0.0:
            raise GearboxFileError(f"{path}: [ranges] {n} = {v!r}: the range of a helix angle must lie above 0 (a spur "
                                   "stage is built as such and has no helix angle to fit)")
        out[n] = (float(v[0]), float(v[1]))
    return out


def _pairs_for_ranges(path, where, stage: int, args, kw, ranges):
    """The contact pairs to track for a stage whose module, helix angle or face width has
    a range: enough for every value in it (the largest ceil(eps_gamma) over the range's
    corners, and 9 helix angles across its range, since eps_alpha falls as eps_beta rises),
    checking that each of those geometries is valid. None (the default) without a range."""
    given = kw.get("n_pairs")
    box = {}
    for key, pos, to_si in _GEOMETRY_ARGS:
        name = f"{key}_{stage}" if f"{key}_{stage}" in ranges else key
        if name in ranges:
            box[pos] = (ranges[name], to_si, name)
    if not box:
        return given
    if args[3] == 0.0:
        raise GearboxFileError(f"{path}: [ranges] a spur stage ({where}) has no macro-geometry to fit")
    axes = []
    for pos in (2, 3, 4):
        if pos in box:
            (lo, hi), to_si, _ = box[pos]
            vals = np.linspace(lo, hi, 9) if pos == 3 else np.array([lo, hi])
            axes.append([float(x) * to_si for x in vals])
        else:
            axes.append([args[pos]])
    need = 1
    rest = {k: v for k, v in kw.items() if k not in ("n_pairs", "breakage")}
    for m_n in axes[0]:
        for beta in axes[1]:
            for b in axes[2]:
                a = list(args)
                a[2], a[3], a[4] = m_n, beta, b
                try:
                    st = GearStage(*a, stiffness_density=1.0e10, name=where, **rest)
                except ValueError as e:
                    raise GearboxFileError(
                        f"{path}: [ranges] the range of {', '.join(v[2] for v in box.values())} holds an invalid "
                        f"geometry at module {m_n * 1e3:g} mm, helix {math.degrees(beta):g} deg, face width "
                        f"{b * 1e3:g} mm: {e}") from None
                need = max(need, st.n_pairs)
    if given is not None and given < need:
        raise GearboxFileError(f"{path}: [{where}] pairs_tracked = {given} is fewer than the {need} contact pairs the "
                               "[ranges] of its geometry reach; raise it or leave it out")
    return need if given is None else given


def _with_file_errors(stage, st: dict, val, i: int):
    """`stage` with the manufacturing errors its `[[stage]]` table `st` gives: a
    `quality_grade` draw (stream `error_seed`), then each explicit key over it, then the
    means over the teeth (`profile_slope_mean_pinion_um`, ...) over the lists."""
    from ..model.errors import GEARS, GearErrors, draw_gear_errors, wear_pattern

    grade, seed = st.get("quality_grade"), int(val(st, "error_seed"))
    out = {}
    for gi, gear in enumerate(GEARS):
        z = stage.z_p if gear == "pinion" else stage.z_g
        var_key = "wear_tooth_variation" if gear == "pinion" else "wear_tooth_variation_gear"
        keys = [f"runout_{gear}_um", f"runout_phase_{gear}_deg", f"pitch_deviation_{gear}_um",
                f"profile_slope_{gear}_um", f"lead_slope_{gear}_um", f"wear_factor_{gear}", var_key]
        means = {"profile_slope": f"profile_slope_mean_{gear}_um", "lead_slope": f"lead_slope_mean_{gear}_um"}
        if grade is None and not any(k in st for k in keys + list(means.values())):
            out[gear] = None
            continue
        if grade is not None and not 1 <= grade <= 11:
            raise ValueError(f"quality_grade = {grade!r} is not allowed: ISO 1328-1:2013 grades run from 1 to 11")
        e = draw_gear_errors(stage, gear, float(grade), seed, i) if grade is not None else GearErrors(z=z, seed=seed)
        kw = {}
        for k in keys[2:6]:
            if k in st:
                if len(st[k]) != z:
                    raise ValueError(f"{k} has {len(st[k])} values: the {gear} has {z} teeth, one value per tooth")
                kw[k] = np.asarray(st[k], dtype=float) * (1e-6 if k.endswith("_um") else 1.0)
        for field, k in means.items():  # the mean over the teeth, each tooth's departure from it kept
            if k in st:
                a = np.asarray(kw.get(f"{field}_{gear}_um", getattr(e, field)), dtype=float)
                kw[f"{field}_{gear}_um"] = a - a.mean() + 1e-6 * float(st[k])
        e = GearErrors(1e-6 * st[keys[0]] if keys[0] in st else e.runout,
                       math.radians(st[keys[1]]) if keys[1] in st else e.runout_phase,
                       kw.get(keys[2], e.pitch), kw.get(keys[3], e.profile_slope), kw.get(keys[4], e.lead_slope),
                       kw.get(keys[5], e.wear), float(val(st, var_key)), wear_pattern(z, (seed, i, gi)), z=z,
                       grade=e.grade, seed=seed, name=f"{gear} errors")
        out[gear] = e
    return eqx.tree_at(lambda s: (s.errors_p, s.errors_g), stage, (out["pinion"], out["gear"]),
                       is_leaf=lambda x: x is None)


def set_values(data: dict, assignments: dict, path: str = "--set") -> dict:
    """A copy of the parsed gearbox file `data` with `assignments` {name: human value}
    written in, as if the file said so (`gearjax.parameters` names: `key_1` / `key_2` for
    stage 1 / 2, a bare stage key for both). **Raises** `GearboxFileError` for a name the
    file does not hold."""
    import copy

    data = copy.deepcopy(data)
    for name, value in assignments.items():
        try:
            p = parameters.get(name)
        except ValueError as e:
            raise GearboxFileError(f"{path}: {e}") from None
        if p.stage == 0:
            targets = [(data.setdefault("stage", [{}, {}]), j, name) for j in (0, 1)]
        elif p.key is None:
            raise GearboxFileError(f"{path}: {name} is not a key of the gearbox file ({p.description}); sweep it "
                                   "(gearjax sweep) or fit it (gearjax calibrate)")
        elif p.section == "stage":
            targets = [(data.setdefault("stage", [{}, {}]), p.stage - 1, p.key)]
        elif p.section == "":
            targets = [(data, None, p.key)]
        else:
            targets = [(data.setdefault(p.section, {}), None, p.key)]
        for table, j, key in targets:
            if j is None:
                table[key] = value
            elif isinstance(table, list) and len(table) == 2:
                table[j][key] = value
            else:
                raise GearboxFileError(f"{path}: {name}: the gearbox file needs two [[stage]] tables")
    return data


def parse_assignment(text: str) -> tuple:
    """`NAME=VALUE` of the command line's `--set`: VALUE is read as a TOML value (a
    number, a quoted string, a list), and as a plain string where that fails."""
    if "=" not in text:
        raise GearboxFileError(f"--set {text!r}: needs NAME=VALUE, e.g. --set wear_ratio_1=0.05")
    name, raw = (x.strip() for x in text.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return name, value


def thesis_gearbox() -> Gearbox:
    """The embedded default: the thesis gearbox (Brethee 2017, Table 5-1)."""
    return load_gearbox()[0]
