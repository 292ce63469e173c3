"""Gearbox files (TOML, human units at the edge) -> parameter pytrees in SI units.

Every key carries its unit in its name (`_mm`, `_deg`, `_kg`, `_kgm2`, `_n_per_m`,
`_gpa`, `_um`, `_hz`, `_rpm`, `_nm`, `_c`, ...). Unknown keys, missing keys, wrong types
and out-of-range values raise `GearboxFileError` naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from .friction import ConstantFriction, NoFriction, Oil, XuKahramanEHL
from .gearbox import TRANSLATION_NAMES, Bearing, Gearbox, GearStage, Motor, OperatingPoint, Sensor, Shaft
from .stiffness import N_PER_MM_UM, iso6336_stiffness


class GearboxFileError(ValueError):
    """A gearbox file is missing, malformed or holds an invalid value."""


STAGE_KEYS = {
    # key: (required, kind)
    "teeth_pinion": (True, "int"), "teeth_gear": (True, "int"),
    "normal_module_mm": (True, "pos"), "normal_pressure_angle_deg": (False, "pos"),
    "helix_angle_deg": (True, "num"), "face_width_mm": (True, "pos"),
    "profile_shift_pinion": (False, "num"), "profile_shift_gear": (False, "num"),
    "addendum_coefficient": (False, "pos"), "tip_radius_pinion_mm": (False, "pos"),
    "tip_radius_gear_mm": (False, "pos"), "pinion_hand": (True, "hand"),
    "mass_pinion_kg": (True, "pos"), "mass_gear_kg": (True, "pos"),
    "inertia_pinion_kgm2": (False, "pos"), "inertia_gear_kgm2": (False, "pos"),
    "shaft_diameter_pinion_mm": (False, "pos"), "shaft_diameter_gear_mm": (False, "pos"),
    "stiffness_density_n_per_mm_um": (True, "stiff"), "mesh_damping_ratio": (False, "num"),
    "wear_depth_um": (False, "num"), "wear_depth_gear_um": (False, "num"), "roughness_wear_gain": (False, "num"),
    "breakage": (False, "str"), "mesh_phase_mm": (False, "num"),
    "young_modulus_gpa": (False, "pos"), "poisson_ratio": (False, "num"), "roughness_um": (False, "num"),
    "pairs_tracked": (False, "int"),
}
SECTIONS = {
    "shafts": {"torsional_stiffness_nm_per_rad": (True, "list3"), "torsional_damping_nms_per_rad": (True, "list3")},
    "bearings": {"stiffness_n_per_m": (True, "list4x3"), "damping_ns_per_m": (False, "list4x3"),
                 "damping_ratio": (False, "num")},
    "motor": {"inertia_kgm2": (True, "pos"), "controller_bandwidth_hz": (False, "num"),
              "controller_damping": (False, "pos")},
    "load": {"inertia_kgm2": (True, "pos")},
    "oil": {"name": (False, "str"), "viscosity_40c_cst": (True, "pos"), "viscosity_100c_cst": (True, "pos"),
            "density_15c_kg_per_l": (True, "pos"), "thermal_expansion_per_k": (False, "num")},
    "friction": {"model": (False, "str"), "constant_mu": (False, "num"), "smoothing_speed_m_per_s": (False, "pos")},
    "sensor": {"weights": (False, "weights"), "gain": (False, "num")},
    "operating_point": {"speed_rpm": (False, "pos"), "load_nm": (False, "num"), "oil_temp_c": (False, "num")},
}
TOP_KEYS = {"name", "stage", *SECTIONS}
REQUIRED_SECTIONS = ("shafts", "bearings", "motor", "load", "oil")


def default_gearbox_path() -> Path:
    """Path of the embedded thesis gearbox file."""
    return Path(str(resources.files("gearjax") / "data" / "thesis_gearbox.toml"))


def _check_section(path, where, table, spec):
    if not isinstance(table, dict):
        raise GearboxFileError(f"{path}: [{where}] must be a table")
    for k in table:
        if k not in spec:
            raise GearboxFileError(f"{path}: unknown key '{k}' in [{where}]; allowed keys: {', '.join(sorted(spec))}")
    for k, (req, kind) in spec.items():
        if k not in table:
            if req:
                raise GearboxFileError(f"{path}: missing key '{k}' in [{where}]")
            continue
        v = table[k]
        bad = None
        if kind == "int" and (not isinstance(v, int) or isinstance(v, bool)):
            bad = "an integer"
        elif kind in ("num", "pos") and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            bad = "a finite number" + (" with its unit given by the key name" if "_" in k else "")
        elif kind == "pos" and v <= 0:
            bad = "a number > 0"
        elif kind == "str" and not isinstance(v, str):
            bad = "a string"
        elif kind == "hand" and v not in ("LH", "RH"):
            bad = "'LH' or 'RH'"
        elif kind == "stiff" and not (v == "iso" or (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0)):
            bad = "a number > 0 (N/(mm um)) or \"iso\""
        elif kind == "list3" and not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) and x >= 0 for x in v)):
            bad = "a list of 3 numbers >= 0"
        elif kind == "list4x3" and not (isinstance(v, list) and len(v) == 4 and all(
                isinstance(r, list) and len(r) == 3 and all(isinstance(x, (int, float)) and x >= 0 for x in r) for r in v)):
            bad = "a list of 4 lists [x, y, z] of numbers >= 0 (pinion 1, gear 1, pinion 2, gear 2)"
        elif kind == "weights" and not (isinstance(v, dict) and all(n in TRANSLATION_NAMES and isinstance(x, (int, float)) for n, x in v.items())):
            bad = f"a table of weights keyed by DOF name ({', '.join(TRANSLATION_NAMES)})"
        if bad:
            raise GearboxFileError(f"{path}: [{where}] {k} = {v!r} is invalid: expected {bad}")


def load_gearbox(path=None) -> tuple[Gearbox, OperatingPoint]:
    """Load a gearbox file (default: the embedded thesis gearbox).

    **Returns:** `(gearbox, operating_point)`; the operating point comes from the file's
    optional `[operating_point]` table (defaults 1485 rpm, 316 N m, 60 degC).
    """
    path = Path(path) if path is not None else default_gearbox_path()
    if not path.is_file():
        raise GearboxFileError(f"{path}: gearbox file not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise GearboxFileError(f"{path}: not valid TOML: {e}") from None
    return gearbox_from_dict(data, str(path))


def gearbox_from_dict(data: dict, path: str = "<dict>") -> tuple[Gearbox, OperatingPoint]:
    """Build `(Gearbox, OperatingPoint)` from the parsed contents of a gearbox file."""
    for k in data:
        if k not in TOP_KEYS:
            raise GearboxFileError(f"{path}: unknown top-level key '{k}'; allowed: {', '.join(sorted(TOP_KEYS))}")
    stages_raw = data.get("stage")
    if not isinstance(stages_raw, list) or len(stages_raw) != 2:
        raise GearboxFileError(f"{path}: needs exactly two [[stage]] tables (stage 1 then stage 2)")
    for sec in REQUIRED_SECTIONS:
        if sec not in data:
            raise GearboxFileError(f"{path}: missing table [{sec}]")
    for sec, spec in SECTIONS.items():
        if sec in data:
            _check_section(path, sec, data[sec], spec)
    stages = []
    for i, st in enumerate(stages_raw):
        where = f"stage {i + 1}"
        _check_section(path, where, st, STAGE_KEYS)
        mm = 1e-3
        kw = dict(
            alpha_n=math.radians(st.get("normal_pressure_angle_deg", 20.0)),
            x_p=float(st.get("profile_shift_pinion", 0.0)), x_g=float(st.get("profile_shift_gear", 0.0)),
            h_a=float(st.get("addendum_coefficient", 1.0)),
            r_a_p=st["tip_radius_pinion_mm"] * mm if "tip_radius_pinion_mm" in st else None,
            r_a_g=st["tip_radius_gear_mm"] * mm if "tip_radius_gear_mm" in st else None,
            inertia_p=st.get("inertia_pinion_kgm2"), inertia_g=st.get("inertia_gear_kgm2"),
            damping_ratio=float(st.get("mesh_damping_ratio", 0.05)),
            wear_depth=float(st.get("wear_depth_um", 0.0)) * 1e-6,
            wear_depth_gear=float(st.get("wear_depth_gear_um", 0.0)) * 1e-6,
            roughness_wear_gain=float(st.get("roughness_wear_gain", 10.0)),
            mesh_phase=float(st.get("mesh_phase_mm", 0.0)) * mm,
            young_modulus=float(st.get("young_modulus_gpa", 206.0)) * 1e9,
            poisson_ratio=float(st.get("poisson_ratio", 0.3)),
            roughness=float(st.get("roughness_um", 0.07)) * 1e-6,
            bore_radius_p=st["shaft_diameter_pinion_mm"] * mm / 2 if "shaft_diameter_pinion_mm" in st else None,
            bore_radius_g=st["shaft_diameter_gear_mm"] * mm / 2 if "shaft_diameter_gear_mm" in st else None,
            hand=1 if st["pinion_hand"] == "RH" else -1, n_pairs=st.get("pairs_tracked"),
        )
        if "breakage" in st:  # "MODE:SEVERITY[:pinion|gear[:TOOTH]]"
            from .faults import parse_breakage

            parts = st["breakage"].split(":")
            if len(parts) > 2:
                if parts[2] not in ("pinion", "gear"):
                    raise GearboxFileError(f"{path}: [{where}] breakage = {st['breakage']!r}: the gear must be "
                                           "'pinion' or 'gear' (MODE:SEVERITY[:pinion|gear[:TOOTH]])")
                parts[2] = ("p" if parts[2] == "pinion" else "g") + str(i + 1)
            try:
                kw["breakage"] = parse_breakage(":".join(parts))[0]
            except ValueError as e:
                raise GearboxFileError(f"{path}: [{where}] {e}") from None
        args = (st["teeth_pinion"], st["teeth_gear"], st["normal_module_mm"] * mm,
                math.radians(st["helix_angle_deg"]), st["face_width_mm"] * mm,
                float(st["mass_pinion_kg"]), float(st["mass_gear_kg"]))
        try:
            stage = GearStage(*args, stiffness_density=1.0e10, name=where, **kw)
            kl = st["stiffness_density_n_per_mm_um"]
            kl = float(iso6336_stiffness(stage)["k_l"]) if kl == "iso" else float(kl) * N_PER_MM_UM
            stage = GearStage(*args, stiffness_density=kl, name=where, **kw)
        except ValueError as e:
            raise GearboxFileError(f"{path}: {e}") from None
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
        zeta = float(br.get("damping_ratio", 0.05))
        if not 0 <= zeta <= 2:
            raise GearboxFileError(f"{path}: [bearings] damping_ratio = {zeta} out of range [0, 2]")
        masses = [stages[0].mass_p, stages[0].mass_g, stages[1].mass_p, stages[1].mass_g]
        c_b = np.array([2 * zeta * np.sqrt(k_b[i] * masses[i]) for i in range(4)])
    bearings = tuple(Bearing(k_b[i], c_b[i], name=f"bearing {i + 1}") for i in range(4))
    mo = data["motor"]
    motor = Motor(inertia=float(mo["inertia_kgm2"]), bandwidth=2 * math.pi * float(mo.get("controller_bandwidth_hz", 2.0)),
                  zeta=float(mo.get("controller_damping", 1.0)))
    oi = data["oil"]
    oil = Oil(nu40=oi["viscosity_40c_cst"] * 1e-6, nu100=oi["viscosity_100c_cst"] * 1e-6,
              density15=oi["density_15c_kg_per_l"] * 1e3, expansion=float(oi.get("thermal_expansion_per_k", 6.5e-4)))
    if oil.nu100 >= oil.nu40:
        raise GearboxFileError(f"{path}: [oil] viscosity_100c_cst = {oi['viscosity_100c_cst']} must be below viscosity_40c_cst = {oi['viscosity_40c_cst']}")
    fr = data.get("friction", {})
    try:
        friction = make_friction(fr.get("model", "ehl"), mu=float(fr.get("constant_mu", 0.04)),
                                 v_eps=float(fr.get("smoothing_speed_m_per_s", 0.01)), where=f"{path}: [friction] model")
    except ValueError as e:
        raise GearboxFileError(str(e)) from None
    se = data.get("sensor", {})
    weights = None
    if "weights" in se:
        weights = np.zeros(12)
        for n, w in se["weights"].items():
            weights[TRANSLATION_NAMES.index(n)] = w
    sensor = Sensor(weights, float(se.get("gain", 1.0)))
    gearbox = Gearbox(stages=tuple(stages), bearings=bearings, shafts=shafts, motor=motor,
                      load_inertia=float(data["load"]["inertia_kgm2"]), oil=oil, friction=friction, sensor=sensor)
    opd = data.get("operating_point", {})
    try:
        op = OperatingPoint.from_human(opd.get("speed_rpm", 1485.0), opd.get("load_nm", 316.0), opd.get("oil_temp_c", 60.0))
    except ValueError as e:
        raise GearboxFileError(f"{path}: [operating_point] {e}") from None
    return gearbox, op


def make_friction(name: str, mu: float = 0.04, v_eps: float = 0.01, where: str = "friction"):
    """Friction model by name: `none`, `constant` (Coulomb, coefficient `mu`) or `ehl`."""
    if name == "none":
        return NoFriction(v_eps=v_eps)
    if name == "constant":
        return ConstantFriction(mu=mu, v_eps=v_eps)
    if name == "ehl":
        return XuKahramanEHL(v_eps=v_eps)
    raise ValueError(f"{where} = {name!r} is not known; choose 'none', 'constant' or 'ehl'")


def thesis_gearbox() -> Gearbox:
    """The embedded default: the thesis gearbox (Brethee 2017, Table 5-1)."""
    return load_gearbox()[0]
