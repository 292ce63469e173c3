"""What the EHL forward step costs, piece by piece: an ablation ladder.

Each row replaces one more piece of the EHL friction path with a trivial stand-in, at
trace time, and times the RK4 step of `forward_step.py` (one trajectory in a `lax.scan`,
and a `vmap` batch of 32 wear depths): the difference between two rows is what the
removed piece costs. The stand-ins give wrong friction (that is the point: they cost
nothing); the rows are not models to use.

| row | what it removes (cumulative) |
|---|---|
| `ehl` | nothing: `XuKahramanEHL`, the default model |
| `ehl_logs_free` | the five logarithms of the coefficient (`fast_log(x)` -> `0 x + 1`) |
| `ehl_exps_free` | every `jnp.exp` of `gearjax.model.friction` (`-> 0 x + 1`): the three per point (the coefficient's two, the sign's) and the roughness term's one per pair |
| `constant_mu` | the whole Xu-Kahraman coefficient (mu = 0.04), the path otherwise kept |
| `constant_mu_sign_free` | and the smoothed sign's exponential (`tanh_quotient(q, z)` -> `q sign(z) / (1 + 0 z)`) |
| `zero_loads` | and the per-point friction loads (the pair loads are zeros; contact segments and the load per length kept) |
| `no_friction` | and the friction path itself (`NoFriction`) |

`ehl_logs_free` and `ehl_exps_free` are side branches (each against `ehl`), not rungs of
the ladder; the library's `ConstantFriction` (jnp.tanh sign, composition) is timed too,
for reference. XLA fuses a stand-in differently from what it replaces unless the kernel
structure is kept: each stand-in here leaves the kernels of the step as they are (the
sign's stand-in still ends in a division for that reason; `zero_loads` removes the
per-point kernel and its two sums), which the HLO of each variant shows.

Every variant is compiled ahead of time under its stand-in (`jit(...).lower().compile()`),
and the variants are timed in interleaved rounds, the best of `--rounds` per variant, so
that the ratios are measured side by side (this VM's speed drifts by up to 1.4x within
minutes). Usage:

    python benchmarks/forward_breakdown.py [--steps N] [--rounds R] [--batch B] [--quick] [--json OUT]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import re
import sys
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).parent))
from forward_step import make_run  # noqa: E402

import gearjax as gj  # noqa: E402
from gearjax.model import friction as fr  # noqa: E402

PIECE = {  # what the difference between a row and the next rung costs
    "ehl": "the Xu-Kahraman coefficient",
    "ehl_logs_free": "its five logarithms (against ehl)",
    "ehl_exps_free": "its exponentials and the sign's (against ehl)",
    "constant_mu": "the smoothed sign's exponential",
    "constant_mu_sign_free": "the rest of the per-point loads (points, speeds, products, division, two sums)",
    "zero_loads": "the rest of the friction path (load per length, stage sums, torques)",
}
SIDE = ("ehl_logs_free", "ehl_exps_free")
LADDER = ("ehl", "ehl_logs_free", "ehl_exps_free", "constant_mu", "constant_mu_sign_free", "zero_loads", "no_friction",
          "ConstantFriction")


class _JnpFreeExp:
    """`jax.numpy` with a free stand-in for `exp`, for `gearjax.model.friction` only."""

    def __getattr__(self, name):
        return getattr(jnp, name)

    @staticmethod
    def exp(x):
        return 0.0 * x + 1.0


def _zero_loads(self, mid, *args):
    z = jnp.sum(mid * 0.0, axis=-1)  # not folded by XLA (0 x is NaN for x = inf)
    return z, z


@contextlib.contextmanager
def ablated(name):
    """Swap the pieces that `name` removes for stand-ins while a variant is traced."""
    saved = {k: getattr(fr, k) for k in ("fast_log", "xu_kahraman_mu_of", "tanh_quotient", "jnp")}
    saved_loads = fr.XuKahramanEHL.segment_loads
    try:
        if name == "ehl_logs_free":
            fr.fast_log = lambda x: 0.0 * x + 1.0
        if name == "ehl_exps_free":
            fr.jnp = _JnpFreeExp()
        if name in ("constant_mu", "constant_mu_sign_free"):
            fr.xu_kahraman_mu_of = lambda kin, eta0, roughness: 0.04 + 0.0 * kin.v_s
        if name == "constant_mu_sign_free":
            # still ending in a division, as tanh_quotient does: then q sign(z) stays one
            # kernel that the sums read, as the coefficient and sign are (XLA:CPU does not
            # fuse a division with two users); a plain product would be fused into both sums
            fr.tanh_quotient = lambda q, z: (q * jnp.sign(z)) / (1.0 + 0.0 * z)
        if name == "zero_loads":
            fr.XuKahramanEHL.segment_loads = _zero_loads
        yield
    finally:
        for k, v in saved.items():
            setattr(fr, k, v)
        fr.XuKahramanEHL.segment_loads = saved_loads


def gearbox_for(gb, name):
    if name == "no_friction":
        return eqx.tree_at(lambda g: g.friction, gb, gj.NoFriction())
    if name == "ConstantFriction":
        return eqx.tree_at(lambda g: g.friction, gb, gj.ConstantFriction(mu=0.04))
    return gb


def compiled(gb, op, name, steps, batch):
    run = make_run(steps)
    g = gearbox_for(gb, name)
    if batch == 1:
        f, args = run, (g, op)
    else:
        f = jax.jit(lambda r: jax.vmap(lambda x: run(gj.with_wear(g, x), op))(r))
        args = (jnp.linspace(0.0, 0.1, batch),)
    with ablated(name):
        c = f.lower(*args).compile()
    jax.block_until_ready(c(*args))
    return c, args


def loop_kernels(exe) -> int:
    """Kernels (fusions and unfused reductions, copies, slices...) in the largest non-fused
    computation of the optimised HLO: the body of the step loop."""
    comps = re.findall(r"\n%([\w.\-]+) \([^\n]*\{\n(.*?)\n\}", exe.as_text(), re.S)
    counts = [len(re.findall(r"= \S+ (?:fusion|reduce|copy|slice|concatenate|add|dot|custom-call)\(", body))
              for name, body in comps if "fused" not in name and "wrapped" not in name]
    return max(counts)


def measure(gb, op, steps, batch, rounds):
    exe = {n: compiled(gb, op, n, steps, batch) for n in LADDER}
    kernels = {n: loop_kernels(c) for n, (c, _) in exe.items()}
    best = {n: float("inf") for n in LADDER}
    for _ in range(rounds):
        for n, (c, args) in exe.items():
            t0 = time.perf_counter()
            jax.block_until_ready(c(*args))
            best[n] = min(best[n], time.perf_counter() - t0)
    return {n: best[n] / (steps * batch) * 1e6 for n in LADDER}, kernels


def table(us, kernels, label):
    rungs = [n for n in LADDER if n not in SIDE + ("ConstantFriction",)]
    rows = []
    for i, n in enumerate(rungs):
        nxt = rungs[i + 1] if i + 1 < len(rungs) else None
        rows.append({"variant": n, "us": us[n], "piece_us": None if nxt is None else us[n] - us[nxt],
                     "piece": PIECE.get(n, ""), "loop_kernels": kernels[n]})
    for i, n in enumerate(SIDE):
        rows.insert(1 + i, {"variant": n, "us": us[n], "piece_us": us["ehl"] - us[n], "piece": PIECE[n],
                            "loop_kernels": kernels[n]})
    rows.append({"variant": "ConstantFriction", "us": us["ConstantFriction"], "piece_us": None,
                 "piece": "(the library's constant-coefficient model, for reference)",
                 "loop_kernels": kernels["ConstantFriction"]})
    print(f"\n{label}")
    print(f"{'variant':24s} {'us':>8s} {'piece (us)':>11s} {'of ehl':>7s} {'kernels':>8s}  piece: the difference to the next rung")
    for r in rows:
        p = "" if r["piece_us"] is None else f"{r['piece_us']:11.2f}"
        s = "" if r["piece_us"] is None else f"{100 * r['piece_us'] / us['ehl']:6.0f}%"
        print(f"{r['variant']:24s} {r['us']:8.2f} {p:>11s} {s:>7s} {r['loop_kernels']:8d}  {r['piece']}")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--quick", action="store_true", help="smoke mode for CI: few steps, no timing claims")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    steps, rounds, batch = (20, 1, 2) if a.quick else (a.steps, a.rounds, a.batch)
    gb, op = gj.load_gearbox()
    out = {"machine": platform.processor() or platform.machine(), "jax": jax.__version__, "steps": steps,
           "rounds": rounds, "batch": batch}
    one = measure(gb, op, steps, 1, rounds)
    out["one_trajectory"] = table(*one, f"one trajectory, us per RK4 step (best of {rounds} interleaved rounds "
                                       f"of {steps} steps)")
    many = measure(gb, op, max(steps // 8, 10), batch, rounds)
    out["batch_rows"] = table(*many, f"vmap batch of {batch}, us per trajectory-step")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
