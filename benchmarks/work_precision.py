"""Work-precision: error of the 1x-3x mesh-harmonic amplitudes of both stages against a
fine-step reference (RK4, dt = 1.25 us) for each solver and step, with the wall time.

    python benchmarks/work_precision.py [--duration 0.5] [--quick] [--json OUT]

Solvers: fixed-step RK4 / Tsit5 / Dopri8 at several steps, adaptive Tsit5 (PID
controller, `dtmax` 100 us), and implicit Kvaerno5 (adaptive; timed over a short window
only, because its per-step cost makes a full run impractical). Thesis gearbox, EHL
friction, 0.3 s settling, samples at 50 kHz.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

import gearjax as gj

FS = 50_000.0


def harmonics(gb, op, duration, settle, **kw):
    r = gj.simulate(gb, op, duration=duration, settle=settle, fs=FS, sensor_filter="none", **kw)
    jax.block_until_ready(r.q)
    t0 = time.perf_counter()
    r = gj.simulate(gb, op, duration=duration, settle=settle, fs=FS, sensor_filter="none", **kw)
    h = np.asarray(gj.mesh_lines(r).harmonics)
    return h, time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: tiny run, no timing claims")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    gb, op = gj.load_gearbox()
    duration, settle = (0.004, 0.001) if a.quick else (a.duration, 0.3)
    ref_dt = 5e-6 if a.quick else 1.25e-6
    h_ref, t_ref = harmonics(gb, op, duration, settle, dt=ref_dt)
    cases = [("rk4", 5e-6, {})] if a.quick else [
        ("rk4", 2.5e-6, {}), ("rk4", 5e-6, {}), ("rk4", 1e-5, {}), ("rk4", 2e-5, {}),
        ("tsit5", 5e-6, {}), ("tsit5", 1e-5, {}), ("dopri8", 1e-5, {}), ("dopri8", 2e-5, {}),
        ("tsit5", 5e-6, {"adaptive": True, "rtol": 1e-6, "atol": 1e-10}),
        ("tsit5", 5e-6, {"adaptive": True, "rtol": 1e-8, "atol": 1e-12}),
    ]
    rows = []
    for solver, dt, kw in cases:
        try:
            h, wall = harmonics(gb, op, duration, settle, dt=dt, solver=solver, **kw)
            err = float(np.max(np.abs(h / h_ref - 1)))
            rows.append({"solver": solver, "dt_us": dt * 1e6, "adaptive": bool(kw), "rtol": kw.get("rtol"),
                         "max_rel_error": err, "wall_s": wall, "s_per_simulated_s": wall / (duration + settle)})
        except gj.SimulationError as e:
            rows.append({"solver": solver, "dt_us": dt * 1e6, "adaptive": bool(kw), "failed": str(e).splitlines()[0]})
    if not a.quick:  # implicit: time a short window only
        window = 0.005
        r = gj.simulate(gb, op, duration=window, settle=0.0, fs=FS, dt=5e-6, solver="kvaerno5", adaptive=True,
                        sensor_filter="none",
                        rtol=1e-6, atol=1e-10)
        jax.block_until_ready(r.q)
        t0 = time.perf_counter()
        r = gj.simulate(gb, op, duration=window, settle=0.0, fs=FS, dt=5e-6, solver="kvaerno5", adaptive=True,
                        sensor_filter="none",
                        rtol=1e-6, atol=1e-10)
        jax.block_until_ready(r.q)
        wall = time.perf_counter() - t0
        rows.append({"solver": "kvaerno5", "dt_us": None, "adaptive": True, "rtol": 1e-6, "max_rel_error": None,
                     "wall_s": wall, "s_per_simulated_s": wall / window, "note": f"timed over {window} s only"})
    print(f"reference RK4 dt = {ref_dt * 1e6:g} us ({t_ref:.1f} s); error = max over 1x-3x of both stages of |A/A_ref - 1|")
    print(f"{'solver':10s} {'dt (us)':>8s} {'adaptive':>9s} {'max rel. error':>15s} {'s per sim. s':>13s}")
    for r in rows:
        if "failed" in r:
            print(f"{r['solver']:10s} {r['dt_us']:8.3g} {str(r['adaptive']):>9s}  failed: {r['failed']}")
            continue
        e = "-" if r["max_rel_error"] is None else f"{r['max_rel_error']:.2e}"
        d = "-" if r["dt_us"] is None or r["adaptive"] else f"{r['dt_us']:.3g}"
        print(f"{r['solver']:10s} {d:>8s} {str(r['adaptive']):>9s} {e:>15s} {r['s_per_simulated_s']:13.3g}"
              + (f"  ({r['note']})" if "note" in r else ""))
    out = {"machine": platform.processor() or platform.machine(), "jax": jax.__version__, "duration_s": duration,
           "settle_s": settle, "reference_dt_us": ref_dt * 1e6, "rows": rows}
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
