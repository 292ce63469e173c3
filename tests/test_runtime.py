"""`gearjax.use_cpu_cores`: the CPU affinity that sizes XLA:CPU's thread pool."""

import json
import os
import subprocess
import sys

import jax.numpy as jnp
import pytest

import gearjax as gj


def test_use_cpu_cores_rejects_bad_counts_by_name():
    n = len(os.sched_getaffinity(0))
    for bad in (0, -1, n + 1, 1.0, True, "1"):
        with pytest.raises(ValueError, match=rf"cores = .*needs an integer from 1 to {n}"):
            gj.use_cpu_cores(bad)


def test_use_cpu_cores_after_the_runtime_started_raises_and_changes_nothing():
    float(jnp.ones(3).sum())  # the test process's JAX runtime is running now
    before = os.sched_getaffinity(0)
    with pytest.raises(RuntimeError, match="before the first JAX computation.*taskset"):
        gj.use_cpu_cores(1)
    assert os.sched_getaffinity(0) == before


def test_cli_cores_errors_name_the_option(capsys, tmp_path):
    from gearjax.cli import main

    with pytest.raises(SystemExit):
        main(["calibrate", "--targets", str(tmp_path / "none.csv"), "--fit", "mesh_damping_ratio", "--cores", "0"])
    assert "--cores: cores = 0" in capsys.readouterr().err


def test_import_starts_no_runtime_and_use_cpu_cores_pins_a_fresh_process():
    """In a fresh interpreter: importing gearjax starts no JAX runtime, so `use_cpu_cores(1)`
    right after it is in time; the process then runs (and computes) on that one core."""
    code = ("import os, gearjax as gj\n"
            "from jax._src import xla_bridge as xb\n"
            "assert not xb.backends_are_initialized(), 'import gearjax started the JAX runtime'\n"
            "cores = gj.use_cpu_cores(1)\n"
            "import jax, jax.numpy as jnp\n"
            "assert float(jax.jit(lambda x: jnp.sum(x * x))(jnp.arange(4.0))) == 14.0\n"
            "import json; print(json.dumps([cores, sorted(os.sched_getaffinity(0))]))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    cores, now = json.loads(r.stdout.strip().splitlines()[-1])
    assert len(cores) == 1 and now == cores
