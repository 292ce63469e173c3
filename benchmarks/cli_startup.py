"""Start-up of the command line: wall time of `gearjax simulate` in fresh processes, first
and second run against one empty compilation-cache folder, a third at another speed and
load against the same folder, and two runs with the cache off (`--no-compile-cache`),
interleaved.

    python benchmarks/cli_startup.py [--rounds 2] [--duration 1.0] [--settle 0.3] [--sensor-filter F] [--quick]
        [--command "ARGS"] [--against DIR] [--json OUT]

Each run is a new interpreter (`python -m gearjax.cli simulate ...`, progress bar on, as a
user runs it), started in a temporary folder with this checkout first on `PYTHONPATH`; a
round makes a new cache folder, so its first run traces and compiles and its second
finds the programs (traced and compiled); the third, at 1000 rpm and 200 N m, reuses them,
as every float of the gearbox and the operating point is an array. Reported: best and worst of the rounds, and the second run over the
first.

`--command "ARGS"` times `gearjax ARGS` instead of `simulate` (for example `spectrum
run.zip --fs 66666.67 --channel 1 --tach-channel 2 --ppr 10 --teeth 16 24 --order-ratio 1
16/48`; first and second run only). `--against DIR` compares with another checkout of
gearjax (its root folder, e.g. a `git worktree` of an older commit): each round runs a
first and a second run of both, each with its own new cache folder, the order alternating
between rounds; reported are medians and ranges of both and of second over first.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this checkout


def run(args, env, root=ROOT) -> float:
    """Wall seconds of `gearjax ARGS` in a new interpreter that imports gearjax from `root`
    (first on `PYTHONPATH`, started outside any checkout)."""
    env = {**env, "PYTHONPATH": os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])}
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "gearjax.cli", *args], env=env, capture_output=True, text=True,
                       cwd=tempfile.gettempdir())
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise RuntimeError(f"gearjax {' '.join(args)} failed:\n{r.stderr[-2000:]}")
    return dt


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--settle", type=float, default=0.3)
    ap.add_argument("--sensor-filter", choices=("auto", "none", "sinc2"), default=None,
                    help="passed to gearjax simulate (default: not passed, the command's default)")
    ap.add_argument("--quick", action="store_true", help="one round of a 0.01 s run, cache on only (smoke test)")
    ap.add_argument("--command", help="time `gearjax COMMAND` (one quoted string) instead of simulate")
    ap.add_argument("--against", help="root folder of another gearjax checkout to compare with, interleaved")
    ap.add_argument("--json", help="write the results to this file")
    a = ap.parse_args(argv)
    if a.quick:
        a.rounds, a.duration, a.settle = 1, 0.01, 0.0
    sim = ["simulate", "--duration", str(a.duration), "--settle", str(a.settle)]
    if a.sensor_filter is not None:
        sim += ["--sensor-filter", a.sensor_filter]
    if a.command:  # paths that exist here made absolute: the runs start in a temporary folder
        sim = [os.path.abspath(t) if os.path.exists(t) else t for t in shlex.split(a.command)]
    base = {k: v for k, v in os.environ.items() if k not in ("EQX_ON_ERROR", "GEARJAX_COMPILE_CACHE", "PYTHONPATH")}
    if a.against:
        return _compare(a, sim, base)
    other = ["--speed-rpm", "1000", "--load-nm", "200"]
    rows = {"cached first": [], "cached second": [], "cached, other point": [], "no cache first": [],
            "no cache second": []}
    simulate_only = not a.quick and not a.command
    for _ in range(a.rounds):
        with tempfile.TemporaryDirectory() as d:
            env = {**base, "GEARJAX_COMPILE_CACHE": os.path.join(d, "cache")}
            rows["cached first"].append(run(sim, env))
            rows["cached second"].append(run(sim, env))
            if simulate_only:
                rows["cached, other point"].append(run([*sim, *other], env))
                rows["no cache first"].append(run(["--no-compile-cache", *sim], env))
                rows["no cache second"].append(run(["--no-compile-cache", *sim], env))
    rows = {k: v for k, v in rows.items() if v}
    ratio = [s / f for f, s in zip(rows["cached first"], rows["cached second"])]
    print(f"gearjax {' '.join(sim)}, {a.rounds} round(s), wall s (best / worst):")
    for k, v in rows.items():
        print(f"  {k:20s} {min(v):6.2f} / {max(v):6.2f}")
    print(f"  second / first with the cache: {min(ratio):.2f}-{max(ratio):.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"machine": platform.machine(), "cpus": os.cpu_count(), "command": sim, "duration": a.duration,
                       "settle": a.settle, "sensor_filter": a.sensor_filter or "default", "runs_s": rows,
                       "second_over_first": ratio}, f, indent=2)


def _compare(a, sim, base):
    roots = {"this": ROOT, "against": os.path.abspath(a.against)}
    res = {k: {"first": [], "second": []} for k in roots}
    for r in range(a.rounds):
        for name in (("this", "against") if r % 2 == 0 else ("against", "this")):
            with tempfile.TemporaryDirectory() as d:
                env = {**base, "GEARJAX_COMPILE_CACHE": os.path.join(d, "cache")}
                res[name]["first"].append(run(sim, env, roots[name]))
                res[name]["second"].append(run(sim, env, roots[name]))
    print(f"gearjax {' '.join(sim)}, {a.rounds} interleaved round(s), wall s, median (range):")
    for name, v in res.items():
        v["second_over_first"] = [s / f for f, s in zip(v["first"], v["second"])]
        cells = "  ".join(f"{k} {statistics.median(x):.2f} ({min(x):.2f}-{max(x):.2f})" for k, x in v.items())
        print(f"  {name:8s} {roots[name]}: {cells}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"machine": platform.machine(), "cpus": os.cpu_count(), "command": sim, "roots": roots,
                       "rounds": a.rounds, "runs_s": res}, f, indent=2)
    return res

if __name__ == "__main__":
    main()
