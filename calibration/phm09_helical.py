"""Calibrate a model of the PHM 2009 helical test gearbox on its recordings.

1. Targets: the 1x-3x mesh harmonics of both stages (orders 16, 32, 48 and 8, 24; the
   stage-2 2x line, order 16, coincides with stage-1 1x and is left out) of the
   output-plate accelerometer (column 1, volts), order-tracked with the input tachometer
   (`gearjax spectrum`'s analysis), on the three healthy recordings (30, 40, 50 Hz).
2. Fit the mesh damping ratio, both stiffness densities and the sensor / transfer-path
   gain of the model `configs/phm09_helical.toml` (its dimensions are assumptions, stated
   there) to them, with a Gaussian prior of sd `--stiffness-prior-sd` (default 0.3) on
   each stiffness density ratio to its ISO 6336 value (without it, stage-1 stiffness runs
   to 45x ISO, undetermined, and the fit is no better: RMS 17.5 dB), and a prior of
   `--damping-prior` (default 0.065 +- 0.03, the typical range 0.03-0.1 of docs/model/stiffness.md)
   on the damping ratio (with the stiffness prior alone it runs to 1.7, an overdamped mesh,
   and stage-2 stiffness to 0.015x ISO, all flagged undetermined, RMS 9.0 dB).
3. Hold those, add a rectangular breakage on the 24T pinion of stage 2 and fit its
   severity to the chipped-tooth recording (40 Hz): harmonics and the +-1 idler-order
   sidebands of stage 2, analysed over 0.3 s so the sidebands are resolved.

Outcome (README, "Calibration"): it does not fit. The RMS residual is 9-17.5 dB for the
three prior settings tried, the fitted values are unphysical, and the severity depends on
the healthy fit. The model's dimensions and its single gain in place of the housing's
transfer path cannot represent this gearbox.

Writes `results/phm09_helical.{json,md}` and two plots of measured against fitted
amplitudes. Run: `python calibration/phm09_helical.py` (about 10 minutes on the 2-core
development machine). The recordings are read from `../shared/data/phm09-helical/`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import gearjax as gj
from gearjax.files.recording import load_recording, spectrum_analysis
from gearjax.files.targets import rows_from_report, targets_from_rows
from gearjax.model.faults import ToothBreakage, with_breakage
from gearjax.workflows.calibrate import Problem, fit
from gearjax.workflows.plots import plot_calibration
from gearjax.workflows.reports import calibration_report, lines_report

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "data" / "phm09-helical"
CONFIG = HERE / "configs" / "phm09_helical.toml"
HEALTHY = ("helical_1_30hz_High_1.zip", "helical_1_40hz_High_1.zip", "helical_1_50hz_High_1.zip")
CHIPPED = "helical_2_40hz_High_1.zip"
FS = 66666.67  # Hz, README of the data
TEETH, ORDER_RATIO = (16, 24), (1.0, 16 / 48)


def measured(file, load_nm, oil_c, uncertainty_db):
    """Target rows and the report of one recording (channel 1, order-tracked)."""
    rec = load_recording(DATA / file, fs=FS, tach_channel=2, ppr=10, channels=[1])
    lines, fm, fr, _, domain = spectrum_analysis(rec, 0, TEETH, ORDER_RATIO, 3)
    op = {"speed_rpm": float(fr[0] * 60), "channel": rec.names[0], "source": file, "analysis": domain}
    rep = lines_report(lines, fm, fr, op, rec.units[0])
    rows = rows_from_report(rep, file, load_nm, oil_c, uncertainty_db)
    # order 16 holds both stage-1 1x and stage-2 2x: keep it once (as stage 1)
    rows = [r for r in rows if not (r["stage"] == 2 and r["harmonic"] == 2)]
    return rows, rep


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--uncertainty-db", type=float, default=1.0, help="uncertainty of each measured line (dB)")
    ap.add_argument("--max-iter", type=int, default=20)
    ap.add_argument("--damping-prior", type=float, nargs=2, default=(0.065, 0.03), metavar=("MEAN", "SD"),
                    help="Gaussian prior on the mesh damping ratio (SD 0: none)")
    ap.add_argument("--stiffness-prior-sd", type=float, default=0.3,
                    help="sd of the Gaussian prior on each stiffness density, as a fraction of the file's value "
                    "(0: no prior)")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args(argv)
    if not DATA.exists():
        raise SystemExit(f"the PHM09 recordings are not at {DATA}")
    args.out.mkdir(parents=True, exist_ok=True)
    gb, op = gj.load_gearbox(CONFIG)
    load_nm, oil_c = float(op.load_torque), float(op.oil_temperature) - 273.15
    t_start = time.perf_counter()

    # 1-2. healthy: damping, stiffness densities, gain
    rows, reports = [], {}
    for f in HEALTHY:
        r, rep = measured(f, load_nm, oil_c, args.uncertainty_db)
        rows += [x for x in r if x["sideband"] == 0]
        reports[f] = rep
    healthy = targets_from_rows(rows, "PHM09 healthy")
    sd = args.stiffness_prior_sd
    K = "stiffness_density_n_per_mm_um"
    k0 = {f"{K}_{j}": gj.parameters.get(f"{K}_{j}").value(gb, op) for j in (1, 2)}
    priors = {n: (k, sd * k) for n, k in k0.items()} if sd > 0 else {}
    if args.damping_prior[1] > 0:
        priors["mesh_damping_ratio"] = tuple(args.damping_prior)
    p1 = Problem(gb, healthy, ("mesh_damping_ratio", *k0, "sensor_gain"), priors=priors)
    res1 = fit(p1, max_iter=args.max_iter)
    rep1 = calibration_report(p1, res1)
    plot_calibration(args.out / "phm09_healthy_fit.png", rep1)

    # 3. chipped tooth on the 24T pinion of stage 2: its severity, the rest held
    gb1 = with_breakage(p1.fitted_gearbox(res1), ToothBreakage(0.1, "rectangular", "pinion", 0), 2)
    r, rep = measured(CHIPPED, load_nm, oil_c, args.uncertainty_db)
    reports[CHIPPED] = rep
    chipped = targets_from_rows([x for x in r if x["sideband"] == 0 or x["stage"] == 2], "PHM09 chipped")
    p2 = Problem(gb1, chipped, "breakage_severity_2", gj.Settings(settle=0.05, duration=0.3))
    res2 = fit(p2, max_iter=args.max_iter)
    rep2 = calibration_report(p2, res2)
    plot_calibration(args.out / "phm09_breakage_fit.png", rep2)
    seconds = time.perf_counter() - t_start

    out = {"config": str(CONFIG.relative_to(HERE.parent)), "uncertainty_db": args.uncertainty_db,
           "stiffness_prior_sd": sd, "damping_prior": list(args.damping_prior),
           "healthy": rep1, "breakage": rep2, "reports": reports, "seconds": seconds}
    (args.out / "phm09_helical.json").write_text(json.dumps(out, indent=1))
    md = [f"# PHM 2009 helical gearbox: calibration ({seconds / 60:.1f} min)", "",
          "Written by `calibration/phm09_helical.py`; model `calibration/configs/phm09_helical.toml` "
          f"(assumed dimensions). Line uncertainty {args.uncertainty_db} dB; prior sd on the stiffness densities "
          f"{sd or 'none'}; prior on the damping ratio {args.damping_prior[0]} +- {args.damping_prior[1]}.", ""]
    for title, rp in (("Healthy recordings (30, 40, 50 Hz): harmonics", rep1),
                      ("Chipped 24T pinion (40 Hz): harmonics and stage-2 +-1 sidebands", rep2)):
        md += [f"## {title}", "", rp["message"], "", "| parameter | value | std error | determined |", "|---|---|---|---|"]
        md += [f"| {n} | {v['value']:.4g} {v['unit']} | {v['std_error']:.3g} | {'yes' if v['determined'] else 'NO'} |"
               for n, v in rp["parameters"].items()]
        md += ["", "| rpm | stage | line | measured (V) | fitted (V) | residual (dB) |", "|---|---|---|---|---|---|"]
        for t in rp["targets"]:
            line = f"{t['harmonic']}x" + ("" if t["sideband"] == 0 else f"{t['sideband']:+d}")
            md.append(f"| {t['speed_rpm']:.0f} | {t['stage']} | {line}{' (upper bound)' if t['upper_bound'] else ''} | "
                      f"{t['measured']:.3g} | {t['fitted']:.3g} | {t['residual_db']:+.1f} |")
        res_db = np.array([t["residual_db"] for t in rp["targets"] if not t["upper_bound"]])
        md += ["", f"RMS residual of the detected lines: {np.sqrt(np.mean(res_db**2)):.1f} dB, worst "
               f"{np.max(np.abs(res_db)):.1f} dB.", ""]
    (args.out / "phm09_helical.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
