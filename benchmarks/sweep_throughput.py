"""Sweep throughput: simulations per second for an N-point wear sweep (default 64) through
`gearjax.workflows.sweep` (vmapped chunks), against N sequential single runs in the same process,
and through a 2-worker Dask `LocalCluster`, with and without `pin_workers` (one core per worker).

    python benchmarks/sweep_throughput.py [--points 64] [--chunk 16] [--duration 0.1]
                                          [--settle 0.05] [--quick] [--json OUT]

Each path is warmed up (compiled) first: the sequential path on one point, the vmap path on
one chunk, the cluster on one chunk per worker; the timed runs exclude compilation. Also
records the peak resident memory of this process (the chunk's trajectories).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import time
from pathlib import Path

import jax
import numpy as np

import gearjax as gj
from gearjax.model.simulate import Settings
from gearjax.workflows.runtime import pin_workers
from gearjax.workflows.sweep import Runner, memory_per_point, sweep, warm_up


def rel_diff(a, b) -> float:
    """Largest relative difference of two sweeps' harmonic amplitudes."""
    return float(np.max(np.abs(a.harmonic_amplitude.values - b.harmonic_amplitude.values)
                        / np.abs(b.harmonic_amplitude.values)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=64)
    ap.add_argument("--chunk", type=int, default=16)
    ap.add_argument("--duration", type=float, default=0.1)
    ap.add_argument("--settle", type=float, default=0.05)
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--quick", action="store_true", help="4 points, chunk 2, 0.01 s + 0.01 s (smoke test)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args(argv)
    if a.quick:
        a.points, a.chunk, a.duration, a.settle = 4, 2, 0.01, 0.01
    gb, op = gj.load_gearbox()
    s = Settings(duration=a.duration, settle=a.settle, sensor_filter="none")  # point samples, as published
    wear = np.linspace(0.0, 0.1, a.points)
    grid = {"wear_ratio_1": wear}
    rows = []

    # sequential single runs (one compiled function, a Python loop)
    one = jax.jit(lambda w: gj.mesh_lines(gj.simulate(gj.with_wear(gb, w), op, duration=s.duration, settle=s.settle,
                                                      dt=s.dt, sensor_filter="none")).harmonics)
    jax.block_until_ready(one(0.0))
    t0 = time.perf_counter()
    seq = np.stack([np.asarray(one(w)) for w in wear])
    t_seq = time.perf_counter() - t0
    rows.append({"path": "sequential single runs", "seconds": t_seq, "sims_per_s": a.points / t_seq})

    # vmapped chunks
    run = Runner(gb, op, ("wear_ratio_1",), s)
    sweep(gb, op, grid={"wear_ratio_1": wear[:a.chunk]}, settings=s, chunk=a.chunk, runner=run, progress=False)
    t0 = time.perf_counter()
    ds = sweep(gb, op, grid=grid, settings=s, chunk=a.chunk, runner=run, progress=False)
    t_vmap = time.perf_counter() - t0
    assert run.traces == 1
    err = float(np.max(np.abs(ds.harmonic_amplitude.values - seq) / np.abs(seq)))
    rows.append({"path": f"gj.sweep, vmap chunks of {a.chunk}", "seconds": t_vmap, "sims_per_s": a.points / t_vmap,
                 "max_rel_diff_vs_sequential": err})
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    if not a.no_dask:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
                Client(cl) as client:
            warm_up(client, gb, op, ("wear_ratio_1",), s, a.chunk)  # compile on both workers
            t0 = time.perf_counter()
            dd = sweep(gb, op, grid=grid, settings=s, chunk=a.chunk, client=client, progress=False)
            t_dask = time.perf_counter() - t0
        rows.append({"path": f"Dask LocalCluster, 2 workers x 1 thread, chunks of {a.chunk}", "seconds": t_dask,
                     "sims_per_s": a.points / t_dask,
                     "max_rel_diff_vs_local": rel_diff(dd, ds)})
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
                Client(cl) as client:
            client.wait_for_workers(2)
            pinned = pin_workers(client)  # one core each, before their first JAX computation
            warm_up(client, gb, op, ("wear_ratio_1",), s, a.chunk)
            t0 = time.perf_counter()
            dp = sweep(gb, op, grid=grid, settings=s, chunk=a.chunk, client=client, progress=False)
            t_pin = time.perf_counter() - t0
        rows.append({"path": "the same, each worker pinned to one core (pin_workers)", "seconds": t_pin,
                     "sims_per_s": a.points / t_pin, "worker_cores": sorted(pinned.values()),
                     "max_rel_diff_vs_local": rel_diff(dp, ds)})
    print(f"{a.points}-point wear sweep, {s.settle} s + {s.duration} s per point at dt = {s.dt:g} s, EHL friction")
    print(f"{'path':<55} {'s':>8} {'sims/s':>8}")
    for r in rows:
        print(f"{r['path']:<55} {r['seconds']:8.2f} {r['sims_per_s']:8.2f}")
    print(f"vmap / sequential speed-up per simulation: {t_seq / t_vmap:.2f}x; peak RSS {rss:.0f} MiB "
          f"(estimated trajectory per point {memory_per_point(s) / 2**20:.2f} MiB)")
    out = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(), "jax": jax.__version__,
           "points": a.points, "chunk": a.chunk, "settings": s.__dict__, "rows": rows,
           "vmap_speedup": t_seq / t_vmap, "peak_rss_mib": rss}
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
