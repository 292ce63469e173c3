"""Accuracy and cost of the EHL friction integral: the Gauss rule per contact segment
(`n_gauss`) against the integrand evaluated once per stage at Chebyshev nodes of each flank
(`n_nodes`), on the thesis gearbox.

    python benchmarks/friction_accuracy.py [--quick] [--json OUT] [--no-instantaneous] [--no-harmonics] [--no-speed] [--fs HZ]
                                           [--errors GRADE]

1. Instantaneous friction force F_f and pinion friction torque T_fp of both stages at 500
   states of a trajectory (settled 0.02 s, then 0.01 s at 50 kHz), each method against the
   Gauss rule at 32 points per segment and against the node rule at 48 nodes (two
   references that share nothing but the integrand), and the independent NumPy reference
   (benchmarks/reference_numpy.py) at 64 points against both. Errors as a share of the
   largest |F_f| (|T_fp|) of the stage over the states. Also a box with 0.25 mm of pinion
   wear on stage 1.
2. The 1x-3x mesh harmonics of both stages (settle 0.05 s, 0.1 s analysed) against the
   Gauss rule at 32 points and against 48 nodes (their largest relative error).
3. µs per RK4 step of one trajectory (a `lax.scan` RK4 of 4000 steps, as in
   forward_step.py) and per trajectory-step of a vmap batch of 32 wear depths (1000
   steps), the methods interleaved over rounds, best of each.

`--errors GRADE`: all of it on the thesis gearbox with manufacturing errors of that ISO
1328-1 grade (`gj.with_manufacturing_errors(gb, GRADE, 0)`), where each tooth pair carries
its own load per length and the node rule evaluates its series once per pair; the second
instantaneous case is that box with a per-tooth wear variation (mean 0.05 mm on the stage-1
pinion, coefficient of variation 0.3), and the NumPy reference, which has no manufacturing
errors, is left out.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import gearjax as gj
from gearjax.model.dynamics import build_model, stage_state

HERE = Path(__file__).resolve().parent
GAUSS = (2, 3, 4, 6, 8, 16)
NODES = (6, 8, 10, 12, 16, 24, 32)
CONVERGED = 48  # nodes: the second reference (the Gauss rule at 32 points is itself not converged on stage 2)


def methods(gauss=GAUSS, nodes=NODES):
    return ([(f"gauss {n}", gj.XuKahramanEHL(n_gauss=n)) for n in gauss]
            + [(f"nodes {n}", gj.XuKahramanEHL(n_nodes=n)) for n in nodes])


def friction_at(gb, op, fr, t, q, v):
    """(F_f, T_fp) of both stages at the states (N, 2) each."""
    g = eqx.tree_at(lambda g: g.friction, gb, fr)
    m = build_model(g, op)

    def one(t, q, v):
        s = [stage_state(m, j, t, q, v) for j in range(2)]
        return jnp.stack([x.friction_force for x in s]), jnp.stack([x.friction_torque_p for x in s])

    return [np.asarray(x) for x in jax.jit(jax.vmap(one))(t, q, v)]


def numpy_reference(gb, op, t, q, v, n_gauss=64):
    spec = importlib.util.spec_from_file_location("reference_numpy", HERE / "reference_numpy.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["reference_numpy"] = mod
    spec.loader.exec_module(mod)
    ref = mod.Reference(mod.params_from_gearbox(gb, op), n_gauss=n_gauss)
    ff, tp = np.zeros((len(t), 2)), np.zeros((len(t), 2))
    for i in range(len(t)):
        th = np.asarray(q[i]).copy()
        th[:6] += ref.omega * float(t[i])
        thd = np.asarray(v[i]).copy()
        thd[:6] += ref.omega
        for j in range(2):
            _, ff[i, j], tp[i, j], _ = ref.mesh(j, float(t[i]), th, thd)
    return ff, tp


def rel(a, ref):
    """Largest error over the states as a share of the largest |reference|, per stage (2,)."""
    return np.max(np.abs(a - ref), axis=0) / np.max(np.abs(ref), axis=0)


def instantaneous(gb, op, quick, numpy_row=True):
    r = gj.simulate(gb, op, duration=0.002 if quick else 0.01, settle=0.005 if quick else 0.02)
    t, q, v = r.t, r.q, r.v
    ref_ff, ref_tp = friction_at(gb, op, gj.XuKahramanEHL(n_gauss=32), t, q, v)
    conv_ff, conv_tp = friction_at(gb, op, gj.XuKahramanEHL(n_nodes=CONVERGED), t, q, v)
    rows = []
    if numpy_row:
        sub = slice(None, None, 25 if quick else 5)
        np_ff, np_tp = numpy_reference(gb, op, t[sub], q[sub], v[sub])
        rows.append({"method": "NumPy reference, 64 Gauss points", "F_f": rel(np_ff, ref_ff[sub]).tolist(),
                     "T_fp": rel(np_tp, ref_tp[sub]).tolist(),
                     f"F_f_vs_nodes_{CONVERGED}": rel(np_ff, conv_ff[sub]).tolist(),
                     f"T_fp_vs_nodes_{CONVERGED}": rel(np_tp, conv_tp[sub]).tolist()})
    for name, fr in methods((2, 4) if quick else GAUSS, (8,) if quick else NODES):
        ff, tp = friction_at(gb, op, fr, t, q, v)
        rows.append({"method": name, "F_f": rel(ff, ref_ff).tolist(), "T_fp": rel(tp, ref_tp).tolist(),
                     f"F_f_vs_nodes_{CONVERGED}": rel(ff, conv_ff).tolist(),
                     f"T_fp_vs_nodes_{CONVERGED}": rel(tp, conv_tp).tolist()})
    return rows


def harmonics(gb, op, quick, fs=None):
    kw = dict(duration=0.01, settle=0.005) if quick else dict(duration=0.1, settle=0.05)
    kw["fs"] = fs
    kw["sensor_filter"] = "none"  # point samples, as the published tables
    ref = np.asarray(gj.mesh_lines(gj.simulate(eqx.tree_at(lambda g: g.friction, gb, gj.XuKahramanEHL(n_gauss=32)),
                                               op, **kw)).harmonics)
    rows, h_of = [], {}
    for name, fr in methods((4,) if quick else (2, 4, 6, 8, 16), (8,) if quick else (8, 10, 12, 16, 24, 32, CONVERGED)):
        h = h_of[name] = np.asarray(gj.mesh_lines(gj.simulate(eqx.tree_at(lambda g: g.friction, gb, fr), op,
                                                              **kw)).harmonics)
        e = np.abs(h - ref) / np.abs(ref)
        rows.append({"method": name, "max_rel_error": float(np.max(e)), "per_stage": np.max(e, axis=1).tolist()})
    conv = h_of.get(f"nodes {CONVERGED}")
    for r in rows:  # against the node rule at its highest count, where run
        if conv is not None:
            r[f"max_rel_error_vs_nodes_{CONVERGED}"] = float(np.max(np.abs(h_of[r["method"]] - conv) / np.abs(conv)))
    return rows


def speed(gb, op, quick, rounds):
    sys.path.insert(0, str(HERE))
    from forward_step import make_run

    n = 200 if quick else 4000
    run = make_run(n)
    cases = [(name, eqx.tree_at(lambda g: g.friction, gb, fr))
             for name, fr in methods((4,) if quick else (4, 8), (8,) if quick else (8, 10, 12, 16))]
    for _, g in cases:
        jax.block_until_ready(run(g, op))
    best = {name: np.inf for name, _ in cases}
    for _ in range(1 if quick else rounds):
        for name, g in cases:
            t0 = time.perf_counter()
            jax.block_until_ready(run(g, op))
            best[name] = min(best[name], (time.perf_counter() - t0) / n * 1e6)
    rows = [{"method": k, "us_per_rk4_step": v} for k, v in best.items()]
    # a vmap batch of 32 wear depths (as forward_breakdown.py), µs per trajectory-step
    nb = 100 if quick else 1000
    runb = make_run(nb)
    wear = jnp.linspace(0.0, 0.1, 4 if quick else 32)
    batch = [(name, jax.jit(lambda r, g=g: jax.vmap(lambda x: runb(gj.with_wear(g, x), op))(r))) for name, g in cases]
    for _, f in batch:
        jax.block_until_ready(f(wear))
    bbest = {name: np.inf for name, _ in batch}
    for _ in range(1 if quick else max(2, rounds // 2)):
        for name, f in batch:
            t0 = time.perf_counter()
            jax.block_until_ready(f(wear))
            bbest[name] = min(bbest[name], (time.perf_counter() - t0) / nb / len(wear) * 1e6)
    for r in rows:
        r["us_per_trajectory_step_batch"] = bbest[r["method"]]
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: few states and methods, no claims")
    ap.add_argument("--no-harmonics", action="store_true")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--fs", type=float, help="sample rate of the harmonics' sensor signal, Hz (default: simulate's, "
                    "1/(4 dt) = 50 kHz, where mesh harmonics above 25 kHz fold onto the band; 1/dt = 200 kHz has none "
                    "that matter: docs/model/numerics.md, 'Sampling and aliasing')")
    ap.add_argument("--no-instantaneous", action="store_true")
    ap.add_argument("--errors", type=int, metavar="GRADE",
                    help="the study on the thesis gearbox with manufacturing errors of this ISO 1328-1 grade (seed 0)")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    gb, op = gj.load_gearbox()
    out = {"machine": platform.machine(), "jax": jax.__version__, "harmonics_fs_hz": a.fs or 1 / (4 * 5e-6),
           "errors_grade": a.errors}
    if a.errors is not None:
        gb = gj.with_manufacturing_errors(gb, a.errors, 0)
    if not a.no_instantaneous:
        out["instantaneous"] = instantaneous(gb, op, a.quick, numpy_row=a.errors is None)
        if a.errors is None:
            worn = eqx.tree_at(lambda g: g.stages[0].wear_depth, gb, 2.5e-4)
        else:
            worn = gj.with_wear(gb, 0.05, 1, "pinion", tooth_variation=0.3, seed=1)
        out["instantaneous_worn"] = instantaneous(worn, op, a.quick, numpy_row=a.errors is None)
    for key in ("instantaneous", "instantaneous_worn") if not a.no_instantaneous else ():
        print(f"{key}: largest error / largest |value| over the states, stage 1 / stage 2")
        for r in out[key]:
            extra = (f"   vs {CONVERGED} nodes: F_f {r[f'F_f_vs_nodes_{CONVERGED}'][0]:.2e} / {r[f'F_f_vs_nodes_{CONVERGED}'][1]:.2e}"
                     if f"F_f_vs_nodes_{CONVERGED}" in r else "")
            print(f"  {r['method']:34s} F_f {r['F_f'][0]:.2e} / {r['F_f'][1]:.2e}   T_fp {r['T_fp'][0]:.2e} / {r['T_fp'][1]:.2e}"
                  + extra)
    if not a.no_harmonics:
        out["harmonics"] = harmonics(gb, op, a.quick, a.fs)
        print(f"1x-3x harmonics (sampled at {out['harmonics_fs_hz']:g} Hz) against 32 Gauss points per segment: "
              "largest relative error (stage 1 / stage 2)")
        for r in out["harmonics"]:
            conv = r.get(f"max_rel_error_vs_nodes_{CONVERGED}")
            print(f"  {r['method']:10s} {r['max_rel_error']:.2e}  ({r['per_stage'][0]:.2e} / {r['per_stage'][1]:.2e})"
                  + (f"   vs {CONVERGED} nodes {conv:.2e}" if conv is not None else ""))
    if not a.no_speed:
        out["speed"] = speed(gb, op, a.quick, a.rounds)
        print("µs per RK4 step: one trajectory / per trajectory-step in a vmap batch of 32 (best over interleaved rounds)")
        for r in out["speed"]:
            print(f"  {r['method']:10s} {r['us_per_rk4_step']:.2f} / {r['us_per_trajectory_step_batch']:.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
