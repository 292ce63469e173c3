"""The EHL friction's derivative in two forms, side by side in one process: the cost of
a forward run, of `jax.jacfwd` and of `jax.grad` of the 2nd stage-1 harmonic with respect
to (damping ratio, stiffness density, wear depth), thesis gearbox, RK4 at dt = 5 us.

- `segment` (the default `XuKahramanEHL`): `friction.ehl_segment_loads`, the partial
  derivatives summed over each segment's Gauss points in one XLA kernel;
- `autodiff`: JAX's own derivative of the composition (the base `pair_loads`).

Both give the same numbers; their derivatives agree to rounding (printed). Compile
time is kept apart; each timing is the best of `--repeats` calls, the forms interleaved.

    python benchmarks/derivative_forms.py [--settle 0.02] [--duration 0.08] [--repeats 3] [--quick] [--json OUT]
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

sys.path.insert(0, str(Path(__file__).parent))
from batch_and_gradient import with_params  # noqa: E402

import gearjax as gj  # noqa: E402
from gearjax.model.friction import AbstractFrictionModel  # noqa: E402


class AutodiffEHL(gj.XuKahramanEHL):
    """`XuKahramanEHL` with JAX's own derivative of the composition."""

    def segment_loads(self, *args):
        return AbstractFrictionModel.segment_loads(self, *args)


FORMS = {"segment": gj.XuKahramanEHL, "autodiff": AutodiffEHL}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--settle", type=float, default=0.02, help="settling time (s)")
    ap.add_argument("--duration", type=float, default=0.08, help="analysed time (s)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: a few hundred steps, no timing claims")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    settle, duration, repeats = (0.001, 0.002, 1) if a.quick else (a.settle, a.duration, a.repeats)
    gb0, op = gj.load_gearbox()
    kw = {"duration": duration, "settle": settle, "dt": 5e-6, "sensor_filter": "none"}  # as published
    theta = jnp.array([0.05, 1.09, 1.36])
    steps = (settle + duration) / 5e-6
    compiled, values = {}, {}
    for name, cls in FORMS.items():
        gb = eqx.tree_at(lambda g: g.friction, gb0, cls())

        def loss(th, adjoint, gb=gb):
            return gj.mesh_lines(gj.simulate(with_params(gb, th), op, adjoint=adjoint, **kw)).harmonics[0, 1]

        for mode, f in (("forward", lambda th, loss=loss: loss(th, "auto")),
                        ("jacfwd", jax.jacfwd(lambda th, loss=loss: loss(th, "forward"))),
                        ("grad", jax.grad(lambda th, loss=loss: loss(th, "reverse")))):
            t0 = time.perf_counter()
            c = jax.jit(f).lower(theta).compile()
            compile_s = time.perf_counter() - t0
            values[name, mode] = jax.block_until_ready(c(theta))
            compiled[name, mode] = (c, compile_s)
    best = {k: float("inf") for k in compiled}
    for _ in range(repeats):
        for k, (c, _) in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(c(theta))
            best[k] = min(best[k], time.perf_counter() - t0)
    rows = []
    for (name, mode), (_, compile_s) in compiled.items():
        ref = values["autodiff", mode]
        diff = float(jnp.max(jnp.abs(values[name, mode] - ref)) / jnp.max(jnp.abs(ref)))
        rows.append({"form": name, "mode": mode, "s": best[name, mode], "us_per_step": best[name, mode] / steps * 1e6,
                     "x_forward": best[name, mode] / best[name, "forward"], "compile_s": compile_s,
                     "max_rel_diff_vs_autodiff": diff})
    print(f"{settle} s + {duration} s, {steps:.0f} RK4 steps, best of {repeats}; cores {sorted(os.sched_getaffinity(0))}")
    print(f"{'form':9s} {'mode':8s} {'s':>8s} {'us/step':>9s} {'x forward':>10s} {'compile s':>10s} {'rel. diff':>10s}")
    for r in rows:
        print(f"{r['form']:9s} {r['mode']:8s} {r['s']:8.3f} {r['us_per_step']:9.2f} {r['x_forward']:10.2f} "
              f"{r['compile_s']:10.1f} {r['max_rel_diff_vs_autodiff']:10.1e}")
    out = {"machine": platform.platform(), "processor": platform.processor(), "cpu_count": os.cpu_count(),
           "cores": sorted(os.sched_getaffinity(0)), "jax": jax.__version__, "settle_s": settle,
           "duration_s": duration, "repeats": repeats, "quick": a.quick, "rows": rows}
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
