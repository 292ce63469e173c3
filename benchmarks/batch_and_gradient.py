"""Batch scaling through vmap, compile times, gradient cost and memory, time to a set of
converged mesh harmonics, and the operation count of one vector-field evaluation.

    python benchmarks/batch_and_gradient.py [--quick] [--json OUT] [--skip-batch] [--skip-gradient]
    taskset -c 0 python benchmarks/batch_and_gradient.py --skip-batch --json OUT   # on one core

The JSON records the CPU cores the process may run on (`os.sched_getaffinity`): XLA:CPU
sizes its thread pool from them, and on the 2-core development machine its second thread
slows the gradients (benchmarks/README.md, "Threads").

- batch: us per trajectory-step for vmap batches of 1, 8, 32, 128, fused and per-stage
  equations of motion (`simulate(form=...)`; wear ratios spread
  over 0-10 %), RK4 in a `lax.scan`, EHL friction, dt = 5 us;
- compile: first-call minus second-call time of `simulate` (forward; first call minus the
  best of 3) and of `jax.grad` of a harmonic loss (gradient);
- gradient: wall time and XLA's temporary-buffer size (`memory_analysis`) of the
  gradient of the 2nd stage-1 harmonic with respect to (damping ratio, stiffness density,
  wear depth) over `--seconds` simulated (default 1 s after 0.3 s settling), against the
  forward run (best of 3; each gradient is timed once); diffrax's default `RecursiveCheckpointAdjoint` (binomial checkpointing
  over the steps) keeps the memory bounded; and the same three derivatives in forward
  mode (`jax.jacfwd` with `simulate(adjoint="forward")`, diffrax's `ForwardMode`);
- harmonics: the shortest settling + analysis time whose 1x-3x harmonics are within 1 %
  of a long run, and its wall time after compile (the calibration inner loop), sampled at
  the default 50 kHz and at 200 kHz;
- ops: XLA's flop and transcendental count of one vector-field evaluation
  (`cost_analysis`), and the time that count would take at this CPU's measured
  float64 rate, as the floor the measured time is compared with.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from forward_step import make_run  # noqa: E402

import gearjax as gj  # noqa: E402
from gearjax.model.dynamics import FORMS, build_model, static_equilibrium, vector_field  # noqa: E402


def timed(f, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(f(*args))
    return out, time.perf_counter() - t0


def batch_scaling(gb, op, sizes, steps, form="fused"):
    run = make_run(steps, vector_field=FORMS[form][0])

    @eqx.filter_jit
    def batched(ratios):
        return jax.vmap(lambda r: run(gj.with_wear(gb, r), op))(ratios)

    rows = []
    for n in sizes:
        r = jnp.linspace(0.0, 0.1, n)
        _, first = timed(batched, r)
        _, el = timed(batched, r)
        rows.append({"batch": n, "form": form, "us_per_trajectory_step": el / (n * steps) * 1e6, "first_call_s": first})
    return rows


def with_params(gb, theta):
    return eqx.tree_at(lambda g: (g.stages[0].damping_ratio, g.stages[0].stiffness_density, g.stages[0].wear_depth),
                       gb, (theta[0], theta[1] * 1e10, theta[2] * 1e-4))


def gradient_cost(gb, op, seconds, settle):
    kw = {"duration": seconds, "settle": settle, "dt": 5e-6, "sensor_filter": "none"}  # as published

    def loss(theta, adjoint="auto"):  # "auto": the forward run as a user runs it (RK4Unrolled)
        return gj.mesh_lines(gj.simulate(with_params(gb, theta), op, adjoint=adjoint, **kw)).harmonics[0, 1]

    def loss_rev_mode(theta):  # jax.grad: "reverse" steps with the tableau RK4, the cheaper reverse pass
        return loss(theta, "reverse")

    def loss_fwd_mode(theta):  # forward-mode sensitivities: diffrax.ForwardMode, fused form ("auto")
        return gj.mesh_lines(gj.simulate(with_params(gb, theta), op, adjoint="forward", **kw)).harmonics[0, 1]

    theta = jnp.array([0.05, 1.09, 1.36])
    fwd = jax.jit(loss)
    grad = jax.jit(jax.grad(loss_rev_mode))
    jacf = jax.jit(jax.jacfwd(loss_fwd_mode))
    _, fwd_first = timed(fwd, theta)
    # best of 3 for the 2-3 s forward run (this VM varies up to 30 % between runs); the
    # gradients are timed once each, so the ratios lean against the gradients
    fwd_t = min(timed(fwd, theta)[1] for _ in range(3))
    _, grad_first = timed(grad, theta)
    g, grad_t = timed(grad, theta)
    _, jacf_first = timed(jacf, theta)
    gf, jacf_t = timed(jacf, theta)
    mem = {}
    for name, f in (("forward", fwd), ("gradient", grad), ("jacfwd", jacf)):
        ma = f.lower(theta).compile().memory_analysis()
        mem[name] = None if ma is None else int(ma.temp_size_in_bytes + ma.output_size_in_bytes + ma.argument_size_in_bytes)
    return {"seconds": seconds, "settle": settle, "forward_s": fwd_t, "gradient_s": grad_t, "ratio": grad_t / fwd_t,
            "forward_compile_s": fwd_first - fwd_t, "gradient_compile_s": grad_first - grad_t,
            "forward_bytes": mem["forward"], "gradient_bytes": mem["gradient"], "grad": np.asarray(g).tolist(),
            "jacfwd_s": jacf_t, "jacfwd_ratio": jacf_t / fwd_t, "jacfwd_compile_s": jacf_first - jacf_t,
            "jacfwd_bytes": mem["jacfwd"], "jacfwd_grad": np.asarray(gf).tolist(),
            "max_rel_diff_jacfwd_vs_grad": float(np.max(np.abs(np.asarray(gf) / np.asarray(g) - 1)))}


def harmonics_time(gb, op, tol=0.01, fs=None, sensor_filter="none"):
    """Shortest (settle, duration) whose 1x-3x harmonics of both stages are within `tol`
    of a 0.6 s + 1 s run, and its wall time after compile; sampled at `fs` (Hz, default
    `simulate`'s 50 kHz) through `sensor_filter` (point samples unless said)."""
    def lines(settle, duration):
        return np.asarray(gj.mesh_lines(gj.simulate(gb, op, duration=duration, settle=settle, fs=fs,
                                                         sensor_filter=sensor_filter)).harmonics)

    ref = lines(0.6, 1.0)
    grid = []
    for settle in (0.02, 0.05, 0.1, 0.2, 0.3):
        for duration in (0.05, 0.1, 0.2):
            err = float(np.max(np.abs(lines(settle, duration) / ref - 1)))
            grid.append({"settle_s": settle, "duration_s": duration, "max_rel_error": err})
    ok = [g for g in grid if g["max_rel_error"] <= tol]
    best = min(ok, key=lambda g: g["settle_s"] + g["duration_s"]) if ok else None
    out = {"tolerance": tol, "fs": fs or 50_000.0, "sensor_filter": sensor_filter, "grid": grid, "best": best}
    if best is not None:
        lines(best["settle_s"], best["duration_s"])  # compiled
        t0 = time.perf_counter()
        lines(best["settle_s"], best["duration_s"])
        out["after_compile_s"] = time.perf_counter() - t0
    lines(0.3, 1.0)  # compile (settle 0.3 s with a 1 s window is not in the grid)
    t0 = time.perf_counter()
    lines(0.3, 1.0)
    out["default_after_compile_s"] = time.perf_counter() - t0
    return out


def op_count(gb, op):
    m = build_model(gb, op)
    y = jnp.concatenate([static_equilibrium(m), jnp.zeros(19)])
    vf = jax.jit(vector_field)
    ca = vf.lower(1e-3, y, m).compile().cost_analysis()
    ca = ca[0] if isinstance(ca, list) else ca
    flops = float(ca.get("flops", float("nan")))
    trans = float(ca.get("transcendentals", float("nan")))
    # this CPU's float64 rates on in-cache arrays (4096 values, 32 kB), 200 fused iterations
    x = jnp.linspace(0.1, 1.0, 4096)

    def rate(body, per_elem):
        f = jax.jit(lambda x: jax.lax.fori_loop(0, 200, lambda i, v: body(v), x))
        timed(f, x)
        _, el = timed(f, x)
        return per_elem * 200 * x.size / el

    flop_rate = rate(lambda v: v * 0.999 + 0.001 * v * v, 4)
    trans_rate = rate(lambda v: jnp.log(jnp.exp(v) + 1.0) * 0.5, 2)
    rate, trate = flop_rate, trans_rate
    return {"flops": flops, "transcendentals": trans, "flop_rate": rate, "transcendental_rate": trate,
            "floor_us_per_eval": (flops / rate + trans / trate) * 1e6}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: tiny sizes, no timing claims")
    ap.add_argument("--skip-batch", action="store_true", help="leave out the vmap batch scaling")
    ap.add_argument("--skip-gradient", action="store_true")
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--harmonics-only", action="store_true", help="only the time to converged mesh harmonics")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    gb, op = gj.load_gearbox()
    out = {"machine": platform.processor() or platform.machine(), "jax": jax.__version__,
           "devices": [str(d) for d in jax.devices()], "cpu_cores": sorted(os.sched_getaffinity(0))}
    print(f"running on CPU cores {out['cpu_cores']}")
    sizes, steps = ((1, 2), 20) if a.quick else ((1, 8, 32, 128), 2000)
    if a.harmonics_only:
        a.skip_batch = a.skip_gradient = True
    if not a.skip_batch:
        out["batch"] = batch_scaling(gb, op, sizes, steps, "fused") + batch_scaling(gb, op, sizes, steps, "by_stage")
        print(f"{'batch':>6s} {'form':>9s} {'us per trajectory-step':>24s} {'first call (s)':>15s}")
        for r in out["batch"]:
            print(f"{r['batch']:6d} {r['form']:>9s} {r['us_per_trajectory_step']:24.2f} {r['first_call_s']:15.1f}")
    if not a.harmonics_only:
        out["ops"] = o = op_count(gb, op)
        print(f"vector field: {o['flops']:.0f} flops + {o['transcendentals']:.0f} transcendentals per evaluation; "
              f"at {o['flop_rate'] / 1e9:.2f} Gflop/s and {o['transcendental_rate'] / 1e9:.3f} G transcendentals/s "
              f"the floor is {o['floor_us_per_eval']:.2f} us per evaluation, {4 * o['floor_us_per_eval']:.2f} us per RK4 "
              "step")
    if not a.skip_gradient:
        seconds, settle = (0.002, 0.0) if a.quick else (a.seconds, 0.3)
        out["gradient"] = gradient_cost(gb, op, seconds, settle)
        g = out["gradient"]
        print(f"gradient over {seconds:g} s (+{settle:g} s settling): forward {g['forward_s']:.2f} s, gradient "
              f"{g['gradient_s']:.2f} s ({g['ratio']:.2f}x); compile forward {g['forward_compile_s']:.1f} s, "
              f"gradient {g['gradient_compile_s']:.1f} s; memory forward {g['forward_bytes'] / 1e6:.1f} MB, "
              f"gradient {g['gradient_bytes'] / 1e6:.1f} MB")
        print(f"the same gradient in forward mode (jax.jacfwd, 3 parameters): {g['jacfwd_s']:.2f} s "
              f"({g['jacfwd_ratio']:.2f}x the forward run), compile {g['jacfwd_compile_s']:.1f} s, memory "
              f"{g['jacfwd_bytes'] / 1e6:.1f} MB; largest relative difference from jax.grad "
              f"{g['max_rel_diff_jacfwd_vs_grad']:.1e}")
    if not a.quick:
        # at the default 50 kHz and at the 5 us step's own 200 kHz, where no mesh harmonic
        # folds onto the band (benchmarks/README.md, "Aliasing")
        for key, fs, flt in (("harmonics", None, "none"), ("harmonics_200khz", 200_000.0, "none"),
                             ("harmonics_sinc2", None, "sinc2")):
            out[key] = h = harmonics_time(gb, op, fs=fs, sensor_filter=flt)
            if h["best"] is not None:
                print(f"mesh harmonics at {h['fs'] / 1e3:g} kHz ({flt}) within {100 * h['tolerance']:g} % of a long run: settle "
                      f"{h['best']['settle_s']:g} s + {h['best']['duration_s']:g} s analysed, "
                      f"{h['after_compile_s']:.2f} s after compile (defaults 0.3 + 1 s: "
                      f"{h['default_after_compile_s']:.2f} s)")
            else:
                print(f"at {h['fs'] / 1e3:g} kHz no (settle, duration) in the grid is within the tolerance")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
