"""What mesh-line amplitudes can tell about a gear's per-tooth pitch deviations
(docs/model/errors.md, "What a spectrum determines").

The 13-tooth pinion of the thesis gearbox's stage 2 is given a grade-6 pattern of single
pitch deviations (ISO 1328-1, `draw_gear_errors`, seed 0). The targets are the amplitudes of
the stage-2 mesh harmonics 1x-3x and their sidebands of orders -6..6 at the pinion's
shaft rate (39 lines), at one or two speeds. The script computes the Jacobian of the
weighted log-amplitude residuals with respect to the 13 pitch deviations at the truth and
writes its singular values: the number of well-determined combinations of the deviations.

A first guess would be that amplitudes see only the magnitude |c_k| of each Fourier
coefficient of the cumulative pitch deviation, not its phase, and so fix at most 6 of the
12 free values (13 deviations that close over a revolution). The singular values say
otherwise (results/pitch_identifiability.md). With `--fit` the script also fits the 13
deviations to the noise-free targets from zero, with the grade's Gaussian priors
(`tooth_priors`, which also fix the unobservable mean), and compares them with the truth.

    python calibration/pitch_identifiability.py [--speeds 1485,1200] [--duration 0.2]
        [--fit] [--out calibration/results]

Writes `results/pitch_identifiability.json` and `.md`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np

import gearjax as gj
from gearjax.files.targets import targets_from_rows
from gearjax.model.errors import GearErrors, draw_gear_errors, tooth_names, with_gear_errors
from gearjax.model.simulate import Settings
from gearjax.workflows.calibrate import Problem

ROOT = Path(__file__).resolve().parent


def _contact_loss(gb, speed_rpm, duration) -> dict:
    """How often the stage-2 teeth separate at the first speed (`gj.contact_summary`)."""
    op = gj.OperatingPoint.from_human(speed_rpm, 316.0, 60.0)
    r = gj.simulate(gb, op, duration=duration, settle=0.05, progress=False)
    c = gj.contact_summary(gb, op, r)
    return {k: float(v[1]) for k, v in c.items()}


def _exact_lines(speed_rpm, duration, orders) -> dict:
    """Stage-2 lines of the exact gearbox (no errors): harmonics 1x-3x and sidebands of
    orders 1..`orders` each side at the intermediate shaft's rate (m/s^2)."""
    gb, _ = gj.load_gearbox()
    op = gj.OperatingPoint.from_human(speed_rpm, 316.0, 60.0)
    r = gj.simulate(gb, op, duration=duration, settle=0.05, progress=False)
    fm, fr = np.asarray(r.mesh_frequency), np.asarray(r.shaft_frequency)
    ml = gj.mesh_line_amplitudes(r.sensor, r.fs, [fm[1]], [fr[1]], harmonics=(1, 2, 3),
                                 sidebands=tuple(range(1, orders + 1)), floor=False)
    sb = np.asarray(ml.sidebands)[0]
    return {"harmonics": np.asarray(ml.harmonics)[0].tolist(),
            "sidebands": {f"{i + 1}": {f"{k:+d}": float(sb[i, abs(k) - 1, 0 if k < 0 else 1])
                                       for k in range(-orders, orders + 1) if k} for i in range(3)}}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", default="1485,1200", help="input speeds, rpm, comma separated")
    ap.add_argument("--duration", type=float, default=0.2, help="analysed seconds per run (after 0.05 s settling)")
    ap.add_argument("--orders", type=int, default=6, help="sideband orders 1..N each side")
    ap.add_argument("--scale", type=float, default=1.0, help="factor on the grade-6 pattern")
    ap.add_argument("--fit", action="store_true", help="also fit the deviations from zero (minutes)")
    ap.add_argument("--max-iter", type=int, default=30)
    ap.add_argument("--out", default=str(ROOT / "results"))
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    gj.use_compilation_cache()

    gb, _ = gj.load_gearbox()
    truth = args.scale * np.asarray(draw_gear_errors(gb.stages[1], "pinion", 6, 0, 1).pitch)
    gb = with_gear_errors(gb, 2, "pinion", GearErrors(0.0, 0.0, pitch=truth))
    names = tooth_names(gb, "pitch_deviation", 2, "pinion")
    speeds = [float(s) for s in args.speeds.split(",")]
    rows = [{"speed_rpm": sp, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": 2, "harmonic": h, "sideband": sb,
             "amplitude": 1.0} for sp in speeds for h in (1, 2, 3) for sb in range(-args.orders, args.orders + 1)]
    settings = Settings(duration=args.duration, settle=0.05, sidebands=args.orders)
    p = Problem(gb, targets_from_rows(rows, "pitch identifiability"), names, settings=settings)
    theta = p.theta_of(dict(zip(names, (truth * 1e6).tolist())))
    t0 = time.perf_counter()
    a = np.asarray(jax.jit(p.amplitudes)(theta)[0])
    p = Problem(gb, targets_from_rows([r | {"amplitude": float(x)} for r, x in zip(rows, a)], "pitch identifiability"),
                names, settings=settings)
    # the same deviations one tooth on: the same |c_k|, another phase of the pattern against the mesh
    shifted = np.asarray(jax.jit(p.amplitudes)(p.theta_of(dict(zip(names, (np.roll(truth, 1) * 1e6).tolist()))))[0])
    shift_db = 20 * np.log10(shifted / a)
    J = np.asarray(p.compiled.jac(theta))
    seconds = time.perf_counter() - t0
    s = np.linalg.svd(J, compute_uv=False)
    rel = s / s[0]
    out = {
        "truth_um": (truth * 1e6).tolist(), "speeds_rpm": speeds, "targets": len(rows),
        "duration_s": args.duration, "orders": args.orders, "sigma_db": float(p.targets.uncertainty_db[0]),
        "singular_values": s.tolist(), "relative": rel.tolist(),
        "above_1e-2": int(np.sum(rel > 1e-2)), "above_1e-4": int(np.sum(rel > 1e-4)), "seconds": seconds,
        "upper_bounds": int(np.sum(p.upper)), "scale": args.scale,
        "shift_one_tooth_db": {"max_abs": float(np.abs(shift_db).max()), "rms": float(np.sqrt(np.mean(shift_db**2))),
                               "per_target": shift_db.tolist()},
        "contact_loss_stage2": _contact_loss(gb, speeds[0], args.duration),
        "exact_gears": _exact_lines(speeds[0], args.duration, args.orders),
    }
    if args.fit:
        from gearjax.model.errors import tooth_priors
        from gearjax.workflows.calibrate import fit

        pf = Problem(gb, p.targets, names, settings=settings, priors=tooth_priors(gb, "pitch_deviation", 2, "pinion", 6))
        t1 = time.perf_counter()
        res = fit(pf, max_iter=args.max_iter, progress=True, theta0=pf.theta_of(dict.fromkeys(names, 0.0)))
        got = np.array([res.values[n] for n in names])
        want = truth * 1e6
        err = (got - got.mean()) - (want - want.mean())
        out["fit"] = {"values_um": got.tolist(), "error_um": err.tolist(), "rms_error_um": float(np.sqrt(np.mean(err**2))),
                      "rms_truth_um": float(np.sqrt(np.mean((want - want.mean()) ** 2))), "loss": res.loss,
                      "iterations": res.iterations, "seconds": time.perf_counter() - t1, "message": res.message,
                      "std_errors_um": [res.std_errors[n] for n in names],
                      "loss_at_truth": float(pf.loss(theta))}  # its prior term: the targets are the truth's
    Path(args.out).mkdir(parents=True, exist_ok=True)
    name = "pitch_identifiability" + ("" if args.scale == 1.0 else f"_x{args.scale:g}")
    (Path(args.out) / f"{name}.json").write_text(json.dumps(out, indent=1))
    lines = ["# Per-tooth pitch deviations from mesh-line amplitudes", "",
             f"Stage-2 pinion (13 teeth), grade-6 pattern (seed 0) times {args.scale:g}, {len(rows)} targets: stage-2 harmonics 1x-3x "
             f"with sidebands of orders -{args.orders}..{args.orders}, at {', '.join(f'{v:g}' for v in speeds)} rpm, "
             f"{args.duration:g} s analysed. Singular values of the Jacobian of the weighted log-amplitude residuals "
             "(1 dB per target) with respect to the 13 deviations (per um), at the truth:", "",
             "| k | singular value | relative to the largest |", "|---|---|---|"]
    lines += [f"| {k + 1} | {v:.4g} | {r:.2e} |" for k, (v, r) in enumerate(zip(s, rel))]
    cl = out["contact_loss_stage2"]
    lines += ["", f"Above 1e-2 of the largest: {out['above_1e-2']}; above 1e-4: {out['above_1e-4']} "
              f"(computed in {seconds:.0f} s). At {speeds[0]:g} rpm the stage-2 teeth separate "
              f"{100 * cl['time_fraction']:.1f} % of the time (mean share of the contact length lost "
              f"{100 * cl['mean_share_lost']:.2f} %, largest {100 * cl['max_share_lost']:.1f} %).",
              "", f"Exact gears at {speeds[0]:g} rpm: stage-2 lines (m/s^2), harmonic, then sideband orders:", "",
              "| harmonic | amplitude | " + " | ".join(f"{k:+d}" for k in range(-args.orders, args.orders + 1) if k) + " |",
              "|---" * (2 + 2 * args.orders) + "|"]
    ex = out["exact_gears"]
    lines += [f"| {i}x | {ex['harmonics'][i - 1]:.3g} | " + " | ".join(f"{v:.2g}" for v in ex["sidebands"][str(i)].values())
              + " |" for i in (1, 2, 3)]
    lines += ["", f"The same deviations moved on by one tooth (every |c_k| the same) change the target amplitudes by "
              f"up to {out['shift_one_tooth_db']['max_abs']:.3g} dB (RMS {out['shift_one_tooth_db']['rms']:.3g} dB)."]
    if "fit" in out:
        f = out["fit"]
        lines += ["", f"Fit from zero with the grade-6 priors: {f['iterations']} iterations, loss {f['loss']:.3g} "
                  f"(the truth's: {f['loss_at_truth']:.3g}), {f['seconds']:.0f} s. Deviations about their mean against "
                  "the truth (um):", "",
                  "| tooth | truth | fitted | standard error |", "|---|---|---|---|"]
        want = np.asarray(out["truth_um"])
        got = np.asarray(f["values_um"])
        lines += [f"| {k} | {w - want.mean():.3f} | {g - got.mean():.3f} | {se:.3f} |"
                  for k, (w, g, se) in enumerate(zip(want, got, f["std_errors_um"]))]
        lines += ["", f"RMS error {f['rms_error_um']:.3g} um against an RMS deviation of {f['rms_truth_um']:.3g} um."]
    (Path(args.out) / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return out


if __name__ == "__main__":
    main()
