"""The EHL friction's derivative in three forms, side by side in one process: the cost of
a forward run, of `jax.jacfwd` and of `jax.grad` of the 2nd stage-1 harmonic with respect
to (damping ratio, stiffness density, wear depth), thesis gearbox, RK4 at dt = 5 us.

- `segment` (the default `XuKahramanEHL`): `friction.ehl_segment_loads`, the partial
  derivatives summed over each segment's Gauss points in one XLA kernel;
- `point`: the hand-written per-point tangent (`ehl_pair_loads` below, built from the
  library's per-point chain rule), through the base `segment_loads`;
- `autodiff`: JAX's own derivative of the composition (the base `pair_loads`).

All three give the same numbers; their derivatives agree to rounding (printed). Compile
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

# the benchmark measures the library's internals: its per-point chain rule
from gearjax.friction import (  # noqa: E402
    AbstractFrictionModel,  # noqa: E402
    _ehl_points,
    _mul,
    _nz,
    _point_tangent,
    _sum,
)


@jax.custom_jvp
def ehl_pair_loads(u, dl, w, omega_p, omega_g, L_AC, L_CB, cos_beta_b, e_eff, roughness, eta0, v_eps):
    """`XuKahramanEHL(v_eps).pair_loads(...)` with a hand-written per-point forward
    derivative (the library's per-point chain rule, `friction._point_tangent`, applied at
    every Gauss point rather than summed per segment)."""
    _, _, qm = _ehl_points(u, dl, w, omega_p, omega_g, L_AC, L_CB, cos_beta_b, e_eff, roughness, eta0, v_eps)
    rho_p = L_AC + u
    axes = tuple(range(1, jnp.ndim(qm)))
    return jnp.sum(qm, axis=axes), jnp.sum(qm * rho_p, axis=axes)


def _ehl_pair_loads_jvp(primals, tangents):
    tangents = tuple(map(_nz, tangents))
    kin, mu, qm = _ehl_points(*primals)
    axes = tuple(range(1, jnp.ndim(qm)))
    out = (jnp.sum(qm, axis=axes), jnp.sum(qm * kin.rho_p, axis=axes))
    dqm = _point_tangent(primals, kin, mu, tangents)
    if dqm is None:
        return out, (jnp.zeros_like(out[0]), jnp.zeros_like(out[1]))
    dqm = jnp.broadcast_to(dqm, jnp.broadcast_shapes(jnp.shape(dqm), qm.shape))
    drho_p = _sum(tangents[5], tangents[0])  # L_AC, u
    dtp = _sum(dqm * kin.rho_p, _mul(qm, drho_p))
    # one reduction of both sums
    d = jnp.sum(jnp.stack([dqm, jnp.broadcast_to(dtp, dqm.shape)]), axis=tuple(a + 1 for a in axes))
    return out, (d[0], d[1])


ehl_pair_loads.defjvp(_ehl_pair_loads_jvp, symbolic_zeros=True)


class PointEHL(gj.XuKahramanEHL):
    """`XuKahramanEHL` with the per-point hand-written derivative (`ehl_pair_loads`)."""

    def pair_loads(self, u, dl, w, omega_p, omega_g, L_AC, L_CB, cos_beta_b, e_eff, roughness, eta0):
        return ehl_pair_loads(u, dl, w, omega_p, omega_g, L_AC, L_CB, cos_beta_b, e_eff, roughness, eta0,
                              self.v_eps)

    def segment_loads(self, *args):
        return AbstractFrictionModel.segment_loads(self, *args)


class AutodiffEHL(gj.XuKahramanEHL):
    """`XuKahramanEHL` with JAX's own derivative of the composition."""

    def segment_loads(self, *args):
        return AbstractFrictionModel.segment_loads(self, *args)


FORMS = {"segment": gj.XuKahramanEHL, "point": PointEHL, "autodiff": AutodiffEHL}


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
    kw = {"duration": duration, "settle": settle, "dt": 5e-6}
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
