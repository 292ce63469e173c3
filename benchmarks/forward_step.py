"""Forward-model cost: microseconds per RK4 step of the thesis gearbox, one trajectory:
the bare vector field in a `lax.scan` RK4 for three friction models, the EHL step with
grade-6 manufacturing errors beside exact gears (alternated in many short runs, the median
of each round's ratio), then the EHL step in diffrax's loop with
two RK4 implementations, and through `gj.simulate` (point samples, and the sinc2 sensor,
whose accelerations come from the saved displacements instead of a vector-field
evaluation per sample).

Separates compile time from run time, warms up, blocks until ready, and measures the
friction models side by side in one process (absolute times on a shared machine are
noise; the ratios are what to compare). Usage:

    python benchmarks/forward_step.py [--steps N] [--error-steps N] [--error-rounds K] [--quick] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import gearjax as gj
from gearjax.model.dynamics import build_model, static_equilibrium, vector_field


def make_run(n_steps: int, dt: float = 5e-6, vector_field=vector_field):
    @jax.jit
    def run(gb, op):
        m = build_model(gb, op)
        y0 = jnp.concatenate([static_equilibrium(m), jnp.zeros(19)])

        def step(y, t):
            ms = m.for_step(t, y)  # what the model holds for the step's stages, as RK4Unrolled does
            k1 = vector_field(t, y, ms)
            k2 = vector_field(t + dt / 2, y + dt / 2 * k1, ms)
            k3 = vector_field(t + dt / 2, y + dt / 2 * k2, ms)
            k4 = vector_field(t + dt, y + dt * k3, ms)
            return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

        return jax.lax.scan(step, y0, jnp.arange(n_steps) * dt)[0]

    return run


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: few steps, no timing claims")
    ap.add_argument("--error-steps", type=int, default=4000, help="steps per run of the manufacturing-error rows")
    ap.add_argument("--error-rounds", type=int, default=40, help="alternations of the manufacturing-error rows")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    n = 200 if a.quick else a.steps
    gb, op = gj.load_gearbox()
    run = make_run(n)
    rows = []
    for name, fr in (("ehl", gj.XuKahramanEHL()), ("constant", gj.ConstantFriction(mu=0.04)), ("none", gj.NoFriction())):
        g = eqx.tree_at(lambda g: g.friction, gb, fr)
        t0 = time.perf_counter()
        jax.block_until_ready(run(g, op))
        compile_s = time.perf_counter() - t0
        el = float("inf")
        for _ in range(1 if a.quick else 5):  # best of 5: the machine is shared
            t0 = time.perf_counter()
            jax.block_until_ready(run(g, op))
            el = min(el, time.perf_counter() - t0)
        rows.append({"friction": name, "us_per_rk4_step": el / n * 1e6, "first_call_s": compile_s, "steps": n})
    base = rows[-1]["us_per_rk4_step"]
    print(f"{'friction':10s} {'us/step':>10s} {'x no-friction':>14s} {'first call (s)':>15s}")
    for r in rows:
        print(f"{r['friction']:10s} {r['us_per_rk4_step']:10.2f} {r['us_per_rk4_step'] / base:14.2f} {r['first_call_s']:15.2f}")
    # manufacturing errors: the EHL step with grade-6 errors on every gear (pair-by-pair contact
    # with the smoothed contact law) beside the exact gears, in alternation: many short runs and
    # the median of each round's ratio, since this machine's speed drifts within a minute and a
    # best of a few long runs can catch one program in a fast spell and the other in a slow one
    err_gb = {"exact gears": gb, "grade-6 errors": gj.with_manufacturing_errors(gb, 6, 0),
              "grade-6 + wear variation": gj.with_wear(gj.with_manufacturing_errors(gb, 6, 0), 0.05, 1, "pinion",
                                                       tooth_variation=0.3, seed=1)}
    n_err = 200 if a.quick else a.error_steps
    run_err = make_run(n_err)
    times = {k: [] for k in err_gb}
    for g in err_gb.values():
        jax.block_until_ready(run_err(g, op))
    for _ in range(1 if a.quick else a.error_rounds):
        for k, g in err_gb.items():
            t0 = time.perf_counter()
            jax.block_until_ready(run_err(g, op))
            times[k].append((time.perf_counter() - t0) / n_err * 1e6)
    exact = times["exact gears"]
    err_rows = []
    for k, v in times.items():
        ratios = [x / e for x, e in zip(v, exact)]
        q1, q3 = np.quantile(ratios, [0.25, 0.75])
        err_rows.append({"gears": k, "us_per_rk4_step_median": float(np.median(v)), "us_per_rk4_step_best": min(v),
                         "x_exact_median": float(np.median(ratios)), "x_exact_quartiles": [float(q1), float(q3)],
                         "x_exact_best": min(v) / min(exact), "rounds": len(v), "steps": n_err})
    for r in err_rows:
        print(f"EHL, {r['gears']:26s} {r['us_per_rk4_step_median']:8.2f} us/step (median)  "
              f"{r['x_exact_median']:.3f} x exact gears (median of {r['rounds']} rounds; quartiles "
              f"{r['x_exact_quartiles'][0]:.3f}-{r['x_exact_quartiles'][1]:.3f}; best over best {r['x_exact_best']:.3f})")
    # the same EHL step through diffrax's loop (saving every 4th step, as simulate does), with
    # the written-out RK4 that simulate uses and with diffrax's tableau RK4; then gj.simulate
    # itself (initial state, sampled accelerations and sensor signal included)
    from gearjax.model.dynamics import initial_state
    from gearjax.model.simulate import RK4, RK4Unrolled

    def diffrax_run(solver):
        @jax.jit
        def f(g, o):
            m = build_model(g, o)
            ts = (jnp.arange(n // 4) + 1) * 4 * 5e-6
            return diffrax.diffeqsolve(diffrax.ODETerm(vector_field), solver, 0.0, n * 5e-6, 5e-6, initial_state(m),
                                       args=m, saveat=diffrax.SaveAt(ts=ts), max_steps=n + 16, throw=False).ys
        return f

    sim_rows = []
    for label, f in (("diffrax, RK4Unrolled", diffrax_run(RK4Unrolled())), ("diffrax, tableau RK4", diffrax_run(RK4())),
                     ("gj.simulate", jax.jit(lambda g, o: gj.simulate(g, o, duration=n * 5e-6, settle=0.0,
                                                                              sensor_filter="none").sensor)),
                     ("gj.simulate, sinc2 sensor", jax.jit(lambda g, o: gj.simulate(
                         g, o, duration=n * 5e-6 - 1e-4, settle=1e-4, sensor_filter="sinc2").sensor))):
        t0 = time.perf_counter()
        jax.block_until_ready(f(gb, op))
        compile_s = time.perf_counter() - t0
        el = float("inf")
        for _ in range(1 if a.quick else 5):
            t0 = time.perf_counter()
            jax.block_until_ready(f(gb, op))
            el = min(el, time.perf_counter() - t0)
        sim_rows.append({"path": label, "us_per_rk4_step": el / n * 1e6, "first_call_s": compile_s, "steps": n})
        print(f"{label:22s} {el / n * 1e6:8.2f} us/step (EHL; first call {compile_s:.2f} s)")
    out = {"machine": platform.processor() or platform.machine(), "jax": jax.__version__, "rows": rows,
           "simulate_rows": sim_rows, "error_rows": err_rows}
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
