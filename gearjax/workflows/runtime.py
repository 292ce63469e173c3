"""How many CPU cores XLA:CPU runs this process on.

XLA:CPU sizes its thread pool from the cores the process may run on (its CPU affinity)
when JAX's CPU runtime starts, at the first JAX computation. With two or more threads it
runs independent kernels at once; whether one core or two is faster for a given job is
measured in benchmarks/README.md ("Threads"). The CPU affinity is the way JAX's maintainers
give to limit its threads (jax-ml/jax#1539): `taskset -c 0 python ...` from the shell, or
`use_cpu_cores` below from Python, before any JAX computation.
"""

from __future__ import annotations

import os

__all__ = ["use_cpu_cores", "pin_workers"]


def _runtime_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - JAX moved its internals; the check is advisory
        return False
    started = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(started()) if started is not None else False


def use_cpu_cores(cores: int) -> list[int]:
    """Restrict this process, and with it XLA:CPU's thread pool, to `cores` CPU cores.

    Call it once, right after `import gearjax` and before any JAX computation (importing
    gearjax starts none): XLA sizes its thread pool when the CPU runtime starts. It sets
    the process's CPU affinity (Linux `sched_setaffinity`) to the first `cores` of the
    cores it may use now, so it also limits NumPy and everything else in the process.

    **Arguments:** `cores`: an integer from 1 to the number of cores the process may use.
    **Returns:** the core numbers chosen. **Raises:** `ValueError` for a bad `cores`;
    `RuntimeError` when JAX's runtime has already started (then start Python under
    `taskset -c 0` instead); `NotImplementedError` where the OS has no CPU affinity call.
    """
    if not hasattr(os, "sched_setaffinity"):
        raise NotImplementedError("use_cpu_cores needs os.sched_setaffinity (Linux); on this system start the "
                                  "process with the OS's own tool for CPU affinity instead")
    avail = sorted(os.sched_getaffinity(0))
    if isinstance(cores, bool) or not isinstance(cores, int) or not 1 <= cores <= len(avail):
        raise ValueError(f"cores = {cores!r}: needs an integer from 1 to {len(avail)}, the number of CPU cores this "
                         f"process may use ({avail})")
    if _runtime_started():
        raise RuntimeError(f"use_cpu_cores({cores}) must come before the first JAX computation of the process: JAX's "
                           f"CPU runtime has already started with its thread pool sized for {len(avail)} cores. Call it "
                           f"right after `import gearjax`, or start Python under `taskset -c 0` (one core)")
    chosen = avail[:cores]
    _pin_process(chosen)
    return chosen


def _pin_process(cores) -> None:
    """Set the CPU affinity of every thread of this process (Linux affinity is per thread;
    threads started later inherit it from their creator)."""
    task = "/proc/self/task"
    tids = [int(t) for t in os.listdir(task)] if os.path.isdir(task) else [0]
    for tid in tids:
        try:
            os.sched_setaffinity(tid, cores)
        except ProcessLookupError:  # the thread has ended meanwhile
            pass


def _pin_worker(core: int):
    """In a Dask worker (`gj.pin_workers`): pin this process to `core` unless its
    JAX runtime has started. Returns (started, the cores it may use now)."""
    started = _runtime_started()
    if not started:
        _pin_process([core])
    return started, sorted(os.sched_getaffinity(0))


def pin_workers(client) -> dict:
    """Give each Dask worker of `client` its own CPU core, before the workers' first JAX
    computation (before `warm_up` or `sweep`).

    XLA:CPU sizes each worker's thread pool from the cores the worker process may use, so
    without this every single-threaded worker still runs XLA on all the cores of its host,
    and the workers compete. On the 2-core development machine pinning the two workers of
    a `LocalCluster(n_workers=2, threads_per_worker=1)` made a 64-point wear sweep 1.35x
    faster (benchmarks/README.md, "Sweep throughput"). Worker i of a host (in
    address order) gets that host's core i, round robin when there are more workers than
    cores.

    **Returns:** {worker address: [core]}. **Raises:** `RuntimeError` naming the workers
    whose JAX runtime has already started (restart them, e.g. `client.restart()`, then
    call this first).
    """
    workers = client.scheduler_info().get("workers", {})
    if not workers:
        raise RuntimeError("pin_workers: the client has no workers yet (wait for them, e.g. client.wait_for_workers(n))")
    avail = client.run(lambda: sorted(os.sched_getaffinity(0)))
    by_host: dict = {}
    for addr in sorted(workers):
        by_host.setdefault(workers[addr].get("host", addr), []).append(addr)
    out, late = {}, []
    for addrs in by_host.values():
        for i, addr in enumerate(addrs):
            started, now = client.run(_pin_worker, avail[addr][i % len(avail[addr])], workers=[addr])[addr]
            if started:
                late.append(addr)
            out[addr] = now
    if late:
        raise RuntimeError(f"pin_workers: the JAX runtime of worker(s) {late} has already started, so their thread "
                           "pools keep their size; restart them (client.restart()) and call pin_workers before "
                           "warm_up or sweep")
    return out
