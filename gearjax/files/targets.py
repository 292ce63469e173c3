"""Calibration targets: measured mesh-harmonic and sideband amplitudes .

A target is one line amplitude at one operating point: stage (1 or 2), harmonic i (>= 1),
sideband j (0 = the harmonic itself, -k / +k = the k-th lower / upper sideband
`i f_m -+ k f_r`), amplitude (> 0, the signal's units) and an optional uncertainty in dB
(default 1 dB). Accepted files:

- the JSON that `gearjax simulate --json` and `gearjax spectrum --json` print (one
  operating point; `spectrum` output lacks load and oil temperature, give them as
  arguments);
- `{"reports": [<such a JSON>, ...]}` for several operating points;
- `{"targets": [{"speed_rpm", "load_nm", "oil_temp_c", "stage", "harmonic", "sideband",
  "amplitude", "uncertainty_db"?}, ...]}`;
- CSV with the header `speed_rpm,load_nm,oil_temp_c,stage,harmonic,sideband,amplitude`
  and optionally `uncertainty_db`, `floor`, `upper_bound`.

`floor` (optional, > 0, units of the amplitude) is the level below which the line cannot
be told from noise or from the leakage of a neighbouring line (a report's `noise_floor`
fills it in). A target below `detect_ratio` times its floor is a non-detection and the fit
uses it as an upper bound only (`gearjax.workflows.calibrate.Problem`). `upper_bound`
(optional, true / false) says so explicitly: the line lies below `amplitude`. A report's
line that is null because it lies below its floor (or below its harmonic's window leakage)
becomes such a target, at that level.

Every problem raises `TargetsError` naming the file, the entry and what is allowed.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np

ROW_KEYS = ("speed_rpm", "load_nm", "oil_temp_c", "stage", "harmonic", "sideband", "amplitude")
OPTIONAL_KEYS = ("uncertainty_db", "floor", "upper_bound")
DEFAULT_UNCERTAINTY_DB = 1.0


class TargetsError(ValueError):
    """A target file or table is malformed or holds an invalid value."""


@dataclasses.dataclass(frozen=True)
class Targets:
    """Target table. `operating_points` (P, 3): speed (rpm), load (N m, output shaft), oil
    temperature (degC); per target (N,): `op_index`, `stage` (1, 2), `harmonic` (>= 1),
    `sideband` (0 harmonic, -k lower, +k upper), `amplitude` (> 0), `uncertainty_db` (> 0)."""

    operating_points: np.ndarray
    op_index: np.ndarray
    stage: np.ndarray
    harmonic: np.ndarray
    sideband: np.ndarray
    amplitude: np.ndarray
    uncertainty_db: np.ndarray
    source: str = ""
    floor: np.ndarray | None = None  # (N,), NaN where not known
    upper_bound: np.ndarray | None = None  # (N,) True: the amplitude only bounds the line from above

    def __post_init__(self):
        if self.floor is None:
            object.__setattr__(self, "floor", np.full(len(self.amplitude), np.nan))
        if self.upper_bound is None:
            object.__setattr__(self, "upper_bound", np.zeros(len(self.amplitude), bool))

    def __len__(self):
        return len(self.amplitude)


def _validate_row(r: dict, where: str):
    from ..model.gearbox import OperatingPoint

    if not isinstance(r, dict):
        raise TargetsError(f"{where}: {r!r} is not a target: a target is an object with the keys {', '.join(ROW_KEYS)}")
    for k in ROW_KEYS:
        if k not in r:
            raise TargetsError(f"{where}: missing '{k}' (a target needs {', '.join(ROW_KEYS)})")
    unknown = set(r) - set(ROW_KEYS) - set(OPTIONAL_KEYS)
    if unknown:
        raise TargetsError(f"{where}: unknown keys {sorted(unknown)}; allowed: {list(ROW_KEYS + OPTIONAL_KEYS)}")
    for k in ROW_KEYS + ("uncertainty_db", "floor"):
        if isinstance(r.get(k), bool):  # float(True) is 1.0: a plausible number from a typo
            raise TargetsError(f"{where}: {k} = {str(r[k]).lower()} is not allowed: it must be a number")
    try:
        vals = {k: float(r[k]) for k in ROW_KEYS}
        unc = float(r.get("uncertainty_db", DEFAULT_UNCERTAINTY_DB))
    except (TypeError, ValueError):
        raise TargetsError(f"{where}: every value must be a number; got {r}") from None
    a = vals["amplitude"]
    if not (math.isfinite(a) and a > 0):
        raise TargetsError(f"{where}: amplitude = {r['amplitude']!r} is not allowed: it must be a finite number > 0 "
                           "(the fit works on log amplitudes)")
    if not (math.isfinite(unc) and unc > 0):
        raise TargetsError(f"{where}: uncertainty_db = {r.get('uncertainty_db')!r} must be a finite number > 0")
    fl = r.get("floor")
    if fl is not None:
        try:
            fl = float(fl)
        except (TypeError, ValueError):
            raise TargetsError(f"{where}: floor = {fl!r} must be a number") from None
        if not (math.isfinite(fl) and fl > 0):
            raise TargetsError(f"{where}: floor = {r['floor']!r} must be a finite number > 0 (or left out)")
    vals["floor"] = math.nan if fl is None else fl
    ub = r.get("upper_bound", False)
    if isinstance(ub, str) and ub.strip().lower() in ("true", "false"):  # CSV
        ub = ub.strip().lower() == "true"
    if not isinstance(ub, bool):
        raise TargetsError(f"{where}: upper_bound = {ub!r} must be true or false (or left out)")
    vals["upper_bound"] = ub
    if vals["stage"] not in (1.0, 2.0):
        raise TargetsError(f"{where}: stage = {r['stage']!r} is not allowed: the model has stages 1 and 2")
    h, sb = vals["harmonic"], vals["sideband"]
    if not (h.is_integer() and h >= 1):
        raise TargetsError(f"{where}: harmonic = {r['harmonic']!r} must be an integer >= 1")
    if not sb.is_integer():
        raise TargetsError(f"{where}: sideband = {r['sideband']!r} must be an integer (0 harmonic, -k lower, +k upper)")
    try:
        OperatingPoint.from_human(vals["speed_rpm"], vals["load_nm"], vals["oil_temp_c"])
    except ValueError as e:
        raise TargetsError(f"{where}: operating point outside the model's validity: {e}") from None
    return vals, unc


def targets_from_rows(rows, source: str = "targets") -> Targets:
    """Build and validate a `Targets` from dicts with the keys of the module docstring."""
    if not rows:
        raise TargetsError(f"{source}: no targets")
    ops, op_index, cols = [], [], {k: [] for k in ("stage", "harmonic", "sideband", "amplitude", "floor", "unc",
                                                   "upper_bound")}
    seen = {}
    for n, r in enumerate(rows):
        vals, unc = _validate_row(r, f"{source}: target {n + 1}")
        op = (vals["speed_rpm"], vals["load_nm"], vals["oil_temp_c"])
        line = op + (vals["stage"], vals["harmonic"], vals["sideband"])
        if line in seen:  # the same line twice would count twice in the fit
            raise TargetsError(f"{source}: target {n + 1} repeats target {seen[line] + 1} (the same operating point, "
                               f"stage {int(vals['stage'])}, harmonic {int(vals['harmonic'])} and sideband "
                               f"{int(vals['sideband'])}); give each line once")
        seen[line] = n
        if op not in ops:
            ops.append(op)
        op_index.append(ops.index(op))
        for k in ("stage", "harmonic", "sideband", "amplitude", "floor", "upper_bound"):
            cols[k].append(vals[k])
        cols["unc"].append(unc)
    return Targets(np.array(ops), np.array(op_index), np.array(cols["stage"], int), np.array(cols["harmonic"], int),
                   np.array(cols["sideband"], int), np.array(cols["amplitude"]), np.array(cols["unc"]), source,
                   np.array(cols["floor"], float), np.array(cols["upper_bound"], bool))


def rows_from_report(report: dict, where: str, load_nm=None, oil_temp_c=None, uncertainty_db=None) -> list:
    """Target rows from one `gearjax simulate --json` / `gearjax spectrum --json` report."""
    for k in ("operating_point", "harmonics", "sidebands"):
        if k not in report:
            raise TargetsError(f"{where}: not a gearjax report: missing '{k}'")
    op = report["operating_point"]
    speed = op.get("speed_rpm", op.get("shaft_speed_rpm"))
    load = op.get("load_nm", load_nm)
    temp = op.get("oil_temp_c", oil_temp_c)
    for name, v in (("speed_rpm", speed), ("load_nm", load), ("oil_temp_c", temp)):
        if v is None:
            raise TargetsError(f"{where}: the report's operating point has no {name}; give it as an argument "
                               f"({name}=...), as a measured recording does not know it")
    rows = []
    extra = {} if uncertainty_db is None else {"uncertainty_db": uncertainty_db}
    nf = report.get("noise_floor") or {}
    nf_h, nf_s = nf.get("harmonics") or {}, nf.get("sidebands") or {}

    def floor(v):
        return {} if v is None else {"floor": v}

    def row(stage, i, sideband, a, fl, what):
        base = {"speed_rpm": speed, "load_nm": load, "oil_temp_c": temp, "stage": stage, "harmonic": int(i),
                "sideband": sideband, **extra}
        if a is not None:
            return base | {"amplitude": a, **floor(fl)}
        if fl is None:  # null without a floor: nothing to bound it by
            warnings.warn(f"{where}: stage {stage} harmonic {i}: no {what} target, the report has no value and no "
                          "floor for it", stacklevel=3)
            return None
        # below its floor (or its harmonic's leakage): the report has no value, only that the
        # line lies under that level
        return base | {"amplitude": fl, "floor": fl, "upper_bound": True}

    for st, hs in report["harmonics"].items():
        if not st.startswith("stage"):
            raise TargetsError(f"{where}: unknown harmonics key {st!r} (expected 'stage1', 'stage2')")
        stage = int(st[5:])
        for i, a in hs.items():
            rows.append(row(stage, i, 0, a, (nf_h.get(st) or {}).get(i), "harmonic"))
            sb = report["sidebands"].get(st, {}).get(i)
            if sb is not None and str(sb.get("unresolved", "")).startswith("unresolved"):  # the report's window
                warnings.warn(f"{where}: stage {stage} harmonic {i}: no sideband targets, the report has them "
                              f"{sb['unresolved']}", stacklevel=2)
                continue
            if sb is not None:
                sb_f = (nf_s.get(st) or {}).get(i) or {}
                lv = sb.get("below") or {}
                for side, sign in (("lower", -1), ("upper", 1)):
                    fl = sb_f.get(side) if sb.get(side) is not None else lv.get(side, sb_f.get(side))
                    rows.append(row(stage, i, sign, sb.get(side), fl, f"{side} sideband"))
    return [r for r in rows if r is not None]


def load_targets(path, *, load_nm=None, oil_temp_c=None, uncertainty_db=None) -> Targets:
    """Read a target file (formats: module docstring). `load_nm`, `oil_temp_c` fill in
    what a `gearjax spectrum` report lacks; `uncertainty_db` overrides the default 1 dB
    for reports."""
    path = Path(path)
    where = str(path)
    if not path.exists():
        raise TargetsError(f"{where}: file not found")
    if path.suffix.lower() == ".csv":
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            missing = [k for k in ROW_KEYS if k not in (reader.fieldnames or [])]
            if missing:
                raise TargetsError(f"{where}: CSV header lacks {missing}; it needs {','.join(ROW_KEYS)}"
                                   f"[,uncertainty_db]")
            rows = [{k: v for k, v in r.items() if v not in (None, "")} for r in reader]
        return targets_from_rows(rows, where)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise TargetsError(f"{where}: not valid JSON ({e})") from None
    if not isinstance(doc, dict):
        raise TargetsError(f"{where}: expected a JSON object (a gearjax report, or {{'targets': [...]}}, or "
                           "{'reports': [...]})")
    if "targets" in doc:
        if not isinstance(doc["targets"], list):
            raise TargetsError(f"{where}: 'targets' must be a list of target objects")
        return targets_from_rows(doc["targets"], where)
    reports = doc["reports"] if "reports" in doc else [doc]
    rows = []
    for n, rep in enumerate(reports if isinstance(reports, list) else [reports]):
        if not isinstance(rep, dict):
            raise TargetsError(f"{where}: report {n + 1}: {rep!r} is not a gearjax report (a JSON object written by "
                               "gearjax simulate --json or gearjax spectrum --json)")
        rows += rows_from_report(rep, f"{where}: report {n + 1}", load_nm, oil_temp_c, uncertainty_db)
    return targets_from_rows(rows, where)
