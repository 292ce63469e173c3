"""Synthetic calibration: targets made by the model at known parameters, with measurement
noise, then fitted from the default start (the same case as
tests/test_calibrate.py::test_synthetic_recovery_from_the_default_start).

Truth: mesh damping 0.065, stiffness density x1.06 (stage 1) and x0.95 (stage 2) of the
ISO value, stage-1 pinion wear 3 % of L_CD, on the thesis gearbox. Targets: 1x-3x harmonics
and +-1 sidebands of both stages at 1485 and 3590 rpm (3x f_m1, 10.4 kHz, on the 10.5 kHz stage-1 mesh
mode there, so the damping is observable), 3 % multiplicative noise (seed 0). Writes
`results/synthetic_targets.json` (a target file `gearjax calibrate` reads), and
`results/synthetic.{json,md,png}`. Run: `python calibration/synthetic.py` (3.5 minutes
on the 2-core development machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import numpy as np

import gearjax as gj
from gearjax.files.targets import targets_from_rows
from gearjax.workflows.plots import plot_calibration
from gearjax.workflows.reports import calibration_report

HERE = Path(__file__).resolve().parent
K = "stiffness_density_n_per_mm_um"
NAMES = ("mesh_damping_ratio", f"{K}_1", f"{K}_2", "wear_ratio_1")
SPEEDS = (1485.0, 3590.0)


def truth(gb, op) -> dict:
    """The synthetic truth: damping 0.065, stiffness densities 1.06 and 0.95 times the
    gearbox's (ISO 6336), 3 % pinion wear on stage 1."""
    k = [gj.parameters.get(f"{K}_{j}").value(gb, op) for j in (1, 2)]
    return {"mesh_damping_ratio": 0.065, f"{K}_1": 1.06 * k[0], f"{K}_2": 0.95 * k[1], "wear_ratio_1": 0.03}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise", type=float, default=0.03, help="multiplicative noise (fraction, default 0.03)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    gb, op = gj.load_gearbox()
    TRUTH = truth(gb, op)
    sig = 20 * np.log10(1 + args.noise)
    rows = [{"speed_rpm": sp, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": st, "harmonic": h, "sideband": sb,
             "amplitude": 1.0, "uncertainty_db": sig} for sp in SPEEDS for st in (1, 2) for h in (1, 2, 3)
            for sb in (-1, 0, 1)]
    t0 = targets_from_rows(rows, "synthetic")
    p = gj.Problem(gb, t0, NAMES)
    a = np.asarray(jax.jit(p.amplitudes)(p.theta_of(TRUTH))[0])
    noisy = a * np.exp(np.random.default_rng(args.seed).normal(0.0, np.log(1 + args.noise), a.size))
    for r, v in zip(rows, noisy):
        r["amplitude"] = float(v)
    (args.out / "synthetic_targets.json").write_text(json.dumps({"targets": rows}, indent=1))
    p = gj.Problem(gb, dataclasses.replace(t0, amplitude=noisy), NAMES)
    t = time.perf_counter()
    res = gj.fit(p)
    seconds = time.perf_counter() - t
    rep = calibration_report(p, res)
    rep.update(truth=TRUTH, seconds=seconds, noise=args.noise, seed=args.seed)
    (args.out / "synthetic.json").write_text(json.dumps(rep, indent=1))
    plot_calibration(args.out / "synthetic.png", rep)
    md = [f"# Synthetic calibration ({seconds / 60:.1f} min)", "", "Written by `calibration/synthetic.py`.", "",
          res.message, "", "| parameter | truth | fitted | std error | within 2 sd |", "|---|---|---|---|---|"]
    for n in res.names:
        v, se = res.values[n], res.std_errors[n]
        md.append(f"| {n} | {TRUTH[n]:.4g} | {v:.4g} | {se:.2g} | {'yes' if abs(v - TRUTH[n]) <= 2 * se else 'NO'} |")
    md += ["", f"{int(np.sum(res.upper))} of {len(t0)} targets are upper bounds (below twice their floor).", ""]
    (args.out / "synthetic.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
