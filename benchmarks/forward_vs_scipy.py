"""gearjax against the NumPy/SciPy reference (benchmarks/reference_numpy.py), side by side:
wall time per simulated second and the trajectory error of each integrator.

Accuracy metric: the largest error of the 12 translational DOFs over the first `--window`
seconds (default 0.01 s, EHL friction on), relative to their largest value, against
gearjax's RK4 at dt = 0.5 us. (A 1.3-s harmonic comparison would take the SciPy methods
tens of minutes; the trajectory error over a window bounds the harmonic error, and the
reference matches gearjax to 1e-11 at equal steps, tests/test_reference.py.) The wall time
per simulated second of the reference is extrapolated from the window; gearjax's is
measured over the window after compilation, as the best of 5 calls (one call over a
0.01 s window is 20-40 ms, where one-off timings on the shared machine vary by 2x).

    python benchmarks/forward_vs_scipy.py [--window 0.01] [--quick] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import reference_numpy as ref_np  # noqa: E402

import gearjax as gj  # noqa: E402


def gearjax_run(gb, op, window, repeats=5, **kw):
    kw = {"init": "static", **kw}  # the reference starts from the friction-free equilibrium too
    r = gj.simulate(gb, op, duration=window, settle=0.0, **kw)
    jax.block_until_ready(r.q)  # compile
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = gj.simulate(gb, op, duration=window, settle=0.0, **kw)
        jax.block_until_ready(r.q)
        best = min(best, time.perf_counter() - t0)
    return np.asarray(r.t), np.asarray(r.q), best


def equal_accuracy_cost(rows):
    """gearjax's cost (s per simulated s) at each row's error, from a power-law fit
    `error = C dt^p`, cost proportional to 1/dt, through gearjax's RK4 rows."""
    g = [r for r in rows if r["code"] == "gearjax"]
    if len(g) < 2:
        return {}
    dt = np.array([r["steps"] for r in g], dtype=float) ** -1.0
    e = np.array([r["error"] for r in g])
    p, logc = np.polyfit(np.log(dt), np.log(e), 1)
    c0 = np.mean([r["s_per_simulated_s"] * d for r, d in zip(g, dt)])  # cost = c0 / dt
    out = {}
    for r in rows:
        if r.get("error"):
            d = np.exp((np.log(r["error"]) - logc) / p)
            out[r["method"] + "/" + r["code"]] = c0 / d
    return {"order": p, "cost": out}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--window", type=float, default=0.01)
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: tiny window, two methods")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    window = 4e-4 if a.quick else a.window
    gb, op = gj.load_gearbox()
    fs = 50_000.0
    # fine reference
    t_ref, q_ref, _ = gearjax_run(gb, op, window, repeats=1, dt=5e-7, fs=fs)
    scale = np.abs(q_ref[:, 6:]).max()
    rows = []

    def err(t, q):
        n = min(len(q), len(q_ref))
        assert np.allclose(t[:n], t_ref[:n])
        return float(np.abs(q[:n, 6:] - q_ref[:n, 6:]).max() / scale)

    for dt in ((5e-6,) if a.quick else (2.5e-6, 5e-6, 1e-5)):
        t, q, wall = gearjax_run(gb, op, window, dt=dt, fs=fs)
        rows.append({"code": "gearjax", "method": f"RK4 dt={dt * 1e6:g}us", "error": err(t, q),
                     "s_per_simulated_s": wall / window, "steps": round(window / dt)})
    ref = ref_np.Reference(ref_np.params_from_gearbox(gb, op))
    t0 = time.perf_counter()
    t, Y = ref_np.rk4(ref, window, 5e-6, save_every=4)
    wall = time.perf_counter() - t0
    rows.append({"code": "numpy", "method": "RK4 dt=5us", "error": err(t, ref.relative(t, Y)),
                 "s_per_simulated_s": wall / window, "steps": round(window / 5e-6)})
    methods = [("DOP853", 1e-6)] if a.quick else [("RK45", 1e-6), ("DOP853", 1e-6), ("DOP853", 1e-9), ("LSODA", 1e-6),
                                                  ("Radau", 1e-6)]
    t_eval = t_ref
    for m, rtol in methods:
        t0 = time.perf_counter()
        try:
            t, Y, nfev = ref_np.solve(ref, t_eval, method=m, rtol=rtol, atol=rtol * 1e-6)
            wall = time.perf_counter() - t0
            rows.append({"code": "scipy", "method": f"{m} rtol={rtol:g}", "error": err(t, ref.relative(t, Y)),
                         "s_per_simulated_s": wall / window, "nfev": int(nfev)})
        except RuntimeError as e:
            rows.append({"code": "scipy", "method": f"{m} rtol={rtol:g}", "error": None, "failed": str(e)})
    gj_row = next(r for r in rows if r["method"] == "RK4 dt=5us" and r["code"] == "gearjax")
    eq = equal_accuracy_cost(rows)
    for r in rows:
        c = eq.get("cost", {}).get(r["method"] + "/" + r["code"])
        r["x_gearjax_equal_accuracy"] = None if c is None else r["s_per_simulated_s"] / c
    print(f"window {window:g} s, EHL friction, error = max translation error / max translation vs RK4 dt=0.5us")
    print(f"{'code':8s} {'method':22s} {'error':>10s} {'s per sim. s':>13s} {'x gearjax RK4 5us':>18s} "
          f"{'x gearjax, equal error':>23s}")
    for r in rows:
        if r.get("error") is None:
            print(f"{r['code']:8s} {r['method']:22s} failed: {r['failed']}")
            continue
        xe = r.get("x_gearjax_equal_accuracy")
        print(f"{r['code']:8s} {r['method']:22s} {r['error']:10.2e} {r['s_per_simulated_s']:13.3g} "
              f"{r['s_per_simulated_s'] / gj_row['s_per_simulated_s']:18.1f} {'-' if xe is None else f'{xe:.1f}':>23s}")
    out = {"machine": platform.processor() or platform.machine(), "jax": jax.__version__, "window_s": window,
           "rows": rows}
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
