"""How long a 3-parameter fit takes: damping, stiffness density of stage 1 and stage-1 wear,
fitted by Levenberg-Marquardt (`gearjax.workflows.calibrate.fit`) to 1x-3x harmonics of both stages
at 1485 and 3590 rpm made by the model (3 % noise), from the default start.

    python benchmarks/calibration_time.py [--quick] [--json OUT]
    taskset -c 0 python benchmarks/calibration_time.py --json OUT   # on one core (faster here)

Reports compile time (first residual and Jacobian call), iterations, seconds per
iteration (one Jacobian by `jax.jacfwd` plus the trial residuals) and the total.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import gearjax as gj
from gearjax.files.targets import targets_from_rows
from gearjax.model.simulate import Settings
from gearjax.workflows.calibrate import Problem, fit

K1 = "stiffness_density_n_per_mm_um_1"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 iterations of 0.005 s + 0.01 s runs (smoke test)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    gb, op = gj.load_gearbox()
    TRUTH = {"mesh_damping_ratio": 0.065, K1: 1.06 * gj.parameters.get(K1).value(gb, op), "wear_ratio_1": 0.03}
    # point samples, as published
    settings = Settings(settle=0.005, duration=0.01, sensor_filter="none") if a.quick else Settings(sensor_filter="none")
    sig = 20 * np.log10(1.03)
    rows = [{"speed_rpm": sp, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": st, "harmonic": h, "sideband": 0,
             "amplitude": 1.0, "uncertainty_db": sig} for sp in (1485.0, 3590.0) for st in (1, 2) for h in (1, 2, 3)]
    t0 = targets_from_rows(rows, "synthetic")
    names = tuple(TRUTH)
    p = Problem(gb, t0, names, settings)
    th = p.theta_of(TRUTH)
    amp = np.asarray(jax.jit(p.amplitudes)(th)[0])
    noise = np.exp(np.random.default_rng(1).normal(0.0, np.log(1.03), amp.size))
    p = Problem(gb, dataclasses.replace(t0, amplitude=amp * noise), names, settings)
    tc = time.perf_counter()
    # fit() uses the problem's compiled functions (`Problem.compiled`), so compiling them
    # here keeps the compile time out of the fit's time
    jax.block_until_ready(p.compiled.res(p.theta0()))
    jax.block_until_ready(p.compiled.jac(p.theta0()))
    compile_s = time.perf_counter() - tc
    tf = time.perf_counter()
    res = fit(p, max_iter=2 if a.quick else 30, progress=False)
    total = time.perf_counter() - tf
    out = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
           "cpu_cores": sorted(os.sched_getaffinity(0)), "jax": jax.__version__,
           "settings": dataclasses.asdict(settings), "targets": len(t0), "parameters": list(names),
           "truth": TRUTH, "values": res.values, "std_errors": res.std_errors, "loss": res.loss,
           "iterations": res.iterations, "first_call_s": compile_s, "fit_s": total,
           "s_per_iteration": total / max(res.iterations, 1), "message": res.message}
    print(f"3-parameter fit ({', '.join(names)}), {len(t0)} targets, 2 operating points, "
          f"{settings.settle} s + {settings.duration} s per simulation")
    print(f"first residual + Jacobian call (compile and run): {compile_s:.1f} s")
    print(f"fit: {res.iterations} iterations in {total:.1f} s ({out['s_per_iteration']:.1f} s per iteration; "
          "the held-damping stage included)")
    for n in names:
        print(f"  {n:34s} {res.values[n]:.5g} +- {res.std_errors[n]:.2g} (truth {TRUTH[n]:.5g})")
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
