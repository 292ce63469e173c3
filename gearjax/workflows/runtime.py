"""How many CPU cores XLA:CPU runs this process on, and the persistent compilation cache.

XLA:CPU sizes its thread pool from the cores the process may run on (its CPU affinity)
when JAX's CPU runtime starts, at the first JAX computation. With two or more threads it
runs independent kernels at once; whether one core or two is faster for a given job is
measured in benchmarks/README.md ("Threads"). The CPU affinity is the way JAX's maintainers
give to limit its threads (jax-ml/jax#1539): `taskset -c 0 python ...` from the shell, or
`use_cpu_cores` below from Python, before any JAX computation.

`use_compilation_cache` stores compiled programs on disk, so a second process with the
same shapes (a second `gearjax simulate`) does not compile again.
"""

from __future__ import annotations

import os

__all__ = ["use_cpu_cores", "pin_workers", "use_compilation_cache", "default_cache_dir"]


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


CACHE_ENV = "GEARJAX_COMPILE_CACHE"  # "0"/"off"/"false"/"no": no cache; a path: the cache folder


def default_cache_dir() -> str:
    """The folder of gearjax's persistent compilation cache: the user's cache directory by
    the platform's convention (`platformdirs.user_cache_dir`: `$XDG_CACHE_HOME/gearjax` or
    `~/.cache/gearjax` on Linux, `~/Library/Caches/gearjax` on macOS,
    `%LOCALAPPDATA%\\gearjax\\Cache` on Windows), subfolder `jax`."""
    import platformdirs

    return os.path.join(platformdirs.user_cache_dir("gearjax", appauthor=False), "jax")


def use_compilation_cache(path: str | os.PathLike | None = None) -> str | None:
    """Keep the programs XLA compiles in a persistent cache on disk, so that a later process
    with the same shapes loads them instead of compiling again (JAX's persistent
    compilation cache). The command line calls it at start; call it from Python before
    the first simulation to get the same.

    **Arguments:** `path`: the cache folder (default: `$GEARJAX_COMPILE_CACHE` when it
    names a folder, else `default_cache_dir()`). The environment variable
    `GEARJAX_COMPILE_CACHE=0` (or `off`, `false`, `no`) turns the cache off; an explicit
    `path` overrides it. **Returns:** the folder used, or None when the cache is off.
    **Raises:** `OSError` naming the folder when it cannot be created.

    Every program is stored, however quickly it compiles (JAX's
    `jax_persistent_cache_min_compile_time_secs` is set to 0). JAX keys each compiled
    program by the program itself, the JAX version and the device. Beside them, in the
    subfolder `gearjax-programs`, gearjax keeps the traced programs of a simulation and of
    the mesh-line analysis (`jax.export`), keyed by the gearjax source, the library versions,
    the structure and the non-array values of the arguments and the shapes of the arrays,
    so that a later process need not trace them again either (the simulation's only while
    equinox's runtime checks return NaN, as in `gearjax simulate`). Neither ever returns
    another model's result; deleting the folder is always safe.
    """
    import jax

    if path is None:
        env = os.environ.get(CACHE_ENV, "").strip()
        if env.lower() in ("0", "off", "false", "no"):
            return None
        path = env or default_cache_dir()
    path = os.path.abspath(os.path.expanduser(os.fspath(path)))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise OSError(f"compilation cache folder {path!r} cannot be created ({e.strerror}); set {CACHE_ENV} to "
                      f"another folder, or to 0 to run without the cache") from e
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path
