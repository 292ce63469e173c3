"""gearjax against the NumPy/SciPy reference at equal accuracy of the 1x-3x mesh harmonics.

The quantity a user compares: the amplitudes of the first three mesh harmonics of both
stages in the sensor signal, read by `gj.mesh_line_amplitudes` from the same samples
(the last `--duration` seconds of a run of `--settle + --duration` seconds from the
friction-free static equilibrium, EHL friction on, sampled at 200 kHz). Error: the largest
|A / A_ref - 1| over the six lines, A_ref from gearjax's RK4 at dt = 0.625 us.

Why 200 kHz, the rate of the 5 us step: the simulated acceleration carries mesh harmonics
up to the step's own resolution (the 34th of f_m1, 48.8 kHz, is 0.05 m/s^2 on the thesis
gearbox), and point samples at 50 kHz fold them onto the band (48.8 kHz lands at 1193 Hz,
1.8 Hz from 3x f_m2; benchmarks/README.md, "Aliasing"). At 200 kHz the lines compared are
the model's own.

- gearjax: `gj.simulate(init="static")` with RK4 at dt = 1.25, 2.5, 5 us, wall time
  the best of 3 calls after compilation, sensor and sampling included;
- the reference (benchmarks/reference_numpy.py, its own code): NumPy RK4 at dt = 5 us and
  scipy `solve_ivp` (RK45, DOP853, LSODA, Radau) at two tolerances, `t_eval` the sample
  times of the analysed window; wall time of the integration alone (its sensor signal,
  one right-hand side per sample, is computed afterwards and not timed, which favours
  the reference).

"x at equal accuracy" is a row's cost per simulated second divided by gearjax's cost at
the same harmonic error, from a power-law fit of gearjax's error against its cost through
its RK4 rows (an extrapolation where a row is more accurate than gearjax's finest step;
the JSON says which). "x cheapest as accurate" needs no fit: the row's cost over that of
the cheapest gearjax row whose error is no larger (or of gearjax's most accurate row, where
none is, flagged). The SciPy runs take minutes: this is the slow one of the scripts.

    python benchmarks/harmonics_vs_scipy.py [--settle 0.05] [--duration 0.1] [--quick] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import reference_numpy as ref_np  # noqa: E402

import gearjax as gj  # noqa: E402

FS = 200_000.0  # Hz, the sample rate of every run (1 / dt at the coarsest step, 5 us)


def lines(x, resp):
    fr = jnp.stack([resp.shaft_frequency[0], resp.shaft_frequency[1]])
    return np.asarray(gj.mesh_line_amplitudes(jnp.asarray(x), FS, resp.mesh_frequency, fr, floor=False).harmonics)


def gearjax_row(gb, op, settle, duration, dt, repeats=3):
    def run():
        r = gj.simulate(gb, op, duration=duration, settle=settle, dt=dt, fs=FS, init="static", sensor_filter="none")
        jax.block_until_ready(r.sensor)
        return r

    r = run()  # compile
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = run()
        best = min(best, time.perf_counter() - t0)
    return r, best


def fit(rows):
    """log(error) against log(cost) through gearjax's RK4 rows: (slope, intercept, error range)."""
    g = [r for r in rows if r["code"] == "gearjax" and r["error"] > 0]
    c = np.log([r["s_per_simulated_s"] for r in g])
    e = np.log([r["error"] for r in g])
    slope, icpt = np.polyfit(c, e, 1)
    return slope, icpt, (min(r["error"] for r in g), max(r["error"] for r in g))


def against_cheapest(rows):
    """Per row, its cost over that of the cheapest gearjax row at least as accurate
    (`x_cheapest_as_accurate`); where no gearjax row is, over gearjax's most accurate row
    (`gearjax_less_accurate`: the ratio then understates gearjax's cost at equal error). No
    fit: it holds where gearjax's errors do not follow a power law in the step."""
    g = [r for r in rows if r["code"] == "gearjax" and r.get("error")]
    for r in rows:
        if not r.get("error"):
            continue
        ok = [x for x in g if x["error"] <= r["error"] * (1 + 1e-9)]
        base = min(ok, key=lambda x: x["s_per_simulated_s"]) if ok else min(g, key=lambda x: x["error"])
        r["x_cheapest_as_accurate"] = r["s_per_simulated_s"] / base["s_per_simulated_s"]
        r["cheapest_as_accurate"] = base["method"]
        r["gearjax_less_accurate"] = not ok
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--settle", type=float, default=0.05)
    ap.add_argument("--duration", type=float, default=0.1)
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: a few ms, two reference methods")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    settle, duration = (0.001, 0.004) if a.quick else (a.settle, a.duration)
    total = settle + duration
    gb, op = gj.load_gearbox()
    r_ref, _ = gearjax_row(gb, op, settle, duration, 1.25e-6 if a.quick else 6.25e-7, repeats=0)
    a_ref = lines(r_ref.sensor, r_ref)
    t_win = np.asarray(r_ref.t)

    def err(x):
        return float(np.max(np.abs(lines(x, r_ref) / a_ref - 1.0)))

    rows = []
    for dt in ((2.5e-6, 5e-6) if a.quick else (1.25e-6, 2.5e-6, 5e-6)):
        r, wall = gearjax_row(gb, op, settle, duration, dt)
        assert np.allclose(np.asarray(r.t), t_win)
        rows.append({"code": "gearjax", "method": f"RK4 dt={dt * 1e6:g}us", "error": err(r.sensor),
                     "s_per_simulated_s": wall / total})
        print(rows[-1], flush=True)
    ref = ref_np.Reference(ref_np.params_from_gearbox(gb, op))
    t0 = time.perf_counter()
    t, Y = ref_np.rk4(ref, total, 5e-6, save_every=1)
    wall = time.perf_counter() - t0
    keep = np.isin(np.round(t * FS), np.round(t_win * FS))
    assert keep.sum() == len(t_win)
    rows.append({"code": "numpy", "method": "RK4 dt=5us", "error": err(ref.sensor(t[keep], Y[keep])),
                 "s_per_simulated_s": wall / total})
    print(rows[-1], flush=True)
    methods = ([("DOP853", 1e-4)] if a.quick else
               [("RK45", 1e-4), ("RK45", 1e-6), ("DOP853", 1e-4), ("DOP853", 1e-6), ("LSODA", 1e-4), ("LSODA", 1e-6),
                ("Radau", 1e-4)])
    for m, rtol in methods:
        t0 = time.perf_counter()
        try:
            t, Y, nfev = ref_np.solve(ref, t_win, method=m, rtol=rtol, atol=rtol * 1e-6)
        except RuntimeError as e:
            rows.append({"code": "scipy", "method": f"{m} rtol={rtol:g}", "error": None, "failed": str(e)})
            continue
        wall = time.perf_counter() - t0
        rows.append({"code": "scipy", "method": f"{m} rtol={rtol:g}", "error": err(ref.sensor(t, Y)),
                     "s_per_simulated_s": wall / total, "nfev": int(nfev)})
        print(rows[-1], flush=True)
    slope, icpt, (e_lo, e_hi) = fit(rows)
    for r in rows:
        if r.get("error"):
            c = np.exp((np.log(r["error"]) - icpt) / slope)  # gearjax's cost at this error
            r["gearjax_cost_at_equal_error"] = float(c)
            r["x_gearjax_equal_accuracy"] = r["s_per_simulated_s"] / c
            r["extrapolated"] = not (e_lo * (1 - 1e-6) <= r["error"] <= e_hi * (1 + 1e-6))
    against_cheapest(rows)
    print(f"\nsettle {settle:g} s + {duration:g} s analysed, EHL friction; error = max |A/A_ref - 1| over the 1x-3x "
          f"harmonics of both stages, A_ref gearjax RK4 dt={0.625 if not a.quick else 1.25:g}us; "
          f"gearjax error ~ cost^{slope:.2f}")
    print(f"{'code':8s} {'method':18s} {'error':>10s} {'s per sim. s':>13s} {'x at equal accuracy':>20s} "
          f"{'x cheapest as accurate':>23s}")
    for r in rows:
        if r.get("error") is None:
            print(f"{r['code']:8s} {r['method']:18s} failed: {r.get('failed')}")
            continue
        x = r["x_gearjax_equal_accuracy"]
        print(f"{r['code']:8s} {r['method']:18s} {r['error']:10.2e} {r['s_per_simulated_s']:13.3g} "
              f"{x:19.1f}{'*' if r['extrapolated'] else ' '} {r['x_cheapest_as_accurate']:22.1f}"
              f"{'+' if r['gearjax_less_accurate'] else ' '}")
    print("* outside gearjax's measured error range: the fit is extrapolated")
    print("+ no gearjax row is as accurate: against gearjax's most accurate row")
    out = {"machine": platform.processor() or platform.machine(), "jax": jax.__version__, "settle_s": settle,
           "duration_s": duration, "fs": FS, "fit_slope": slope, "rows": rows,
           "reference_harmonics": a_ref.tolist()}
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
