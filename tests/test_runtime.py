"""`gearjax.use_cpu_cores`: the CPU affinity that sizes XLA:CPU's thread pool."""

import json
import os
import pickle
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


def _fresh_interpreter(code: str):
    """Run `code` in a new Python process; **returns** the JSON its last output line holds."""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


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
    cores, now = _fresh_interpreter(code)
    assert len(cores) == 1 and now == cores


def test_use_compilation_cache_folder_and_switches(tmp_path, monkeypatch):
    """The cache folder: made where asked, from GEARJAX_COMPILE_CACHE, off by it, and an
    error naming the folder when it cannot be made. The test process's own cache folder is
    restored afterwards."""
    import jax

    from gearjax.workflows import runtime

    before = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    try:
        got = gj.use_compilation_cache(tmp_path / "a" / "b")
        assert got == str(tmp_path / "a" / "b") and os.path.isdir(got)
        assert jax.config.jax_compilation_cache_dir == got
        monkeypatch.setenv("GEARJAX_COMPILE_CACHE", str(tmp_path / "env"))
        assert gj.use_compilation_cache() == str(tmp_path / "env")
        for off in ("0", "off", "False", " no "):
            monkeypatch.setenv("GEARJAX_COMPILE_CACHE", off)
            assert gj.use_compilation_cache() is None
        monkeypatch.delenv("GEARJAX_COMPILE_CACHE")
        monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
        assert runtime.default_cache_dir().startswith(str(tmp_path / "xdg"))
        (tmp_path / "file").write_text("")
        with pytest.raises(OSError, match=r"compilation cache folder .*file.* cannot be created.*GEARJAX_COMPILE_CACHE"):
            gj.use_compilation_cache(tmp_path / "file" / "sub")
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])


@pytest.mark.slow
def test_cli_stores_its_programs_in_the_compilation_cache(tmp_path):
    """`gearjax simulate` (with its progress bar) in a fresh process leaves its compiled
    programs in the cache folder, the run's main program among them (diffrax's host
    callbacks would keep it out, `gearjax.cli.run`), and its traced programs in the
    program cache; a second process reads them, writes nothing new and prints the same
    numbers, as does a run with --no-compile-cache, which stores nothing."""
    cache = tmp_path / "cache"
    env = {**os.environ, "GEARJAX_COMPILE_CACHE": str(cache)}
    env.pop("EQX_ON_ERROR", None)
    cmd = [sys.executable, "-m", "gearjax.cli", "simulate", "--duration", "0.02", "--settle", "0.0", "--json"]
    first = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    names = os.listdir(cache)
    assert any(n.startswith("jit__advance-") for n in names), names
    assert any(n.startswith("jit__setup-") for n in names) and any(n.startswith("jit__finish-") for n in names)
    programs = sorted((cache / "gearjax-programs").glob("*.bin"))
    # _setup, _advance, _finish, and the mesh lines twice: with the noise floor (a 0.02 s
    # record is too short for one, `mesh_report` says so) and without
    assert len(programs) == 5, programs
    # each compiled afresh, so each keeps its executable, which the second process loads
    # (_setup's linear solve and _finish's eigenvalues call LAPACK: loading them without
    # registering its functions first would crash that process)
    kept = {pickle.loads(p.read_bytes())[0]: pickle.loads(p.read_bytes())[3] for p in programs}
    assert all(e is not None for e in kept.values()), kept.keys()
    assert kept["_setup"][-1] and kept["_finish"][-1] and not kept["_advance"][-1]
    stamps = {p.name: p.stat().st_mtime_ns for p in programs}
    second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    assert json.loads(second.stdout) == json.loads(first.stdout)
    assert {p.name: p.stat().st_mtime_ns for p in (cache / "gearjax-programs").glob("*.bin")} == stamps
    assert sorted(os.listdir(cache)) == sorted(names)  # nothing compiled afresh
    off = tmp_path / "off"
    r = subprocess.run([sys.executable, "-m", "gearjax.cli", "--no-compile-cache", *cmd[3:]],
                       env={**env, "GEARJAX_COMPILE_CACHE": str(off)}, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == json.loads(first.stdout)
    assert not off.exists()


def test_program_cache_reads_back_without_tracing_and_falls_back(tmp_path, monkeypatch):
    """`gearjax._programs.cached`: with the compilation cache on, the first call keeps the
    traced program on disk and a later process (nothing loaded) runs it without tracing,
    with the same numbers and the static values of the result; another static value is
    another program; a value without a stable description, a program holding equinox's
    checks while they raise, and the cache off all run the function itself; a damaged file
    warns, is traced afresh and replaced."""
    import equinox as eqx
    import jax

    from gearjax import _programs as P

    traces = []

    @eqx.filter_jit
    def f(x, scale, *, power):
        traces.append(power)
        return {"y": jnp.sin(x) ** power * scale, "power": power}

    g = P.cached(f)
    monkeypatch.setattr(P, "_loaded", {})
    monkeypatch.setattr(P, "_refused", set())
    folder = tmp_path / "gearjax-programs"
    before = jax.config.jax_compilation_cache_dir
    x = jnp.linspace(0.0, 1.0, 7)
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        out = g(x, 2.0, power=3)
        assert out["power"] == 3 and jnp.array_equal(out["y"], jnp.sin(x) ** 3 * 2.0)
        assert len(list(folder.glob("*.bin"))) == 1
        assert pickle.loads(next(folder.glob("*.bin")).read_bytes())[3] is not None  # compiled afresh
        P._loaded.clear()  # as a new process
        n = len(traces)
        again = g(x + 1.0, 2.0, power=3)
        assert len(traces) == n, "the stored program was traced again"
        assert again["power"] == 3 and jnp.array_equal(again["y"], jnp.sin(x + 1.0) ** 3 * 2.0)
        assert jnp.array_equal(g(x, 3.0, power=3)["y"], jnp.sin(x) ** 3 * 3.0)
        assert len(list(folder.glob("*.bin"))) == 2
        h = P.cached(eqx.filter_jit(lambda v, fn: fn(v)))
        assert jnp.array_equal(h(x, lambda v: v + 1.0), x + 1.0)
        assert P.cached(f, holds_checks=True)(x, 5.0, power=2)["power"] == 2  # checks raise in this process
        assert len(list(folder.glob("*.bin"))) == 2
        for p in folder.glob("*.bin"):
            p.write_bytes(b"not a program")
        P._loaded.clear()
        with pytest.warns(UserWarning, match=r"program cache file .*\.bin could not be read"):
            damaged = g(x, 2.0, power=3)
        assert jnp.array_equal(damaged["y"], out["y"])
        P._loaded.clear()
        n = len(traces)
        g(x, 2.0, power=3)  # the replaced file reads back
        assert len(traces) == n
        jax.config.update("jax_compilation_cache_dir", None)
        assert jnp.array_equal(g(x, 4.0, power=1)["y"], jnp.sin(x) * 4.0)
        assert len(list(folder.glob("*.bin"))) == 2
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_program_cache_keeps_no_executable_read_from_the_compilation_cache(tmp_path, monkeypatch):
    """An executable that XLA's compilation cache supplied serialises without its compiled
    functions (calling it after loading fails), so a program whose code came from there is
    kept as its traced program only, and reads back from that; an executable that loads but
    fails on its first call is replaced by the traced program."""
    import equinox as eqx
    import jax

    from gearjax import _programs as P

    traces = []

    @eqx.filter_jit
    def f(x):
        traces.append(1)
        return jnp.cos(x) * 3.0

    g = P.cached(f)
    monkeypatch.setattr(P, "_loaded", {})
    monkeypatch.setattr(P, "_refused", set())
    folder = tmp_path / "gearjax-programs"
    before = (jax.config.jax_compilation_cache_dir, jax.config.jax_persistent_cache_min_compile_time_secs)
    x = jnp.linspace(0.0, 1.0, 5)
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # XLA's code kept too
        want = g(x)
        (path,) = folder.glob("*.bin")
        assert pickle.loads(path.read_bytes())[3] is not None
        path.unlink()
        P._loaded.clear()
        assert jnp.array_equal(g(x), want)  # traced again, compiled code from the compilation cache
        assert pickle.loads(path.read_bytes())[3] is None
        P._loaded.clear()
        n = len(traces)
        assert jnp.array_equal(g(x + 1.0), jnp.cos(x + 1.0) * 3.0)
        assert len(traces) == n

        def broken(*args):
            def call(*xs):
                raise RuntimeError("NOT_FOUND: Function fusion not found")
            return call

        from jax.experimental import serialize_executable

        monkeypatch.setattr(serialize_executable, "deserialize_and_load", broken)
        load = P._load((b"", None, None, False), lambda: jax.jit(lambda v: v * 2.0))
        assert jnp.array_equal(load(x), x * 2.0) and jnp.array_equal(load(x + 1.0), (x + 1.0) * 2.0)
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])


def test_concrete_values_compile_no_programs_and_import_no_diffrax():
    """In a fresh interpreter: importing gearjax loads no diffrax, and building the thesis
    gearbox, a Welch spectrum and a time synchronous average of a NumPy signal compile no
    JAX program (they compute with NumPy; each eager JAX operation would be a program). The
    listener does see the program of one eager JAX operation afterwards, so the count can
    fail."""
    code = ("import sys, jax, numpy as np, gearjax as gj\n"
            "assert 'diffrax' not in sys.modules, 'import gearjax loaded diffrax'\n"
            "events = []\n"
            "jax.monitoring.register_event_duration_secs_listener(\n"
            "    lambda name, secs, **kw: events.append(name) if name.endswith('backend_compile_duration') else None)\n"
            "gb, op = gj.load_gearbox()\n"
            "x = np.sin(2 * np.pi * 1000 * np.arange(8192) / 50e3)\n"
            "f, a = gj.welch_spectrum(x, 50e3, nperseg=2048)\n"
            "s = gj.tsa(x, np.linspace(0.0, 20 * np.pi, 8192))\n"
            "before = len(events)\n"
            "jax.numpy.sin(jax.numpy.ones(3)).block_until_ready()\n"
            "import json; print(json.dumps([before, len(events), 'diffrax' in sys.modules]))\n")
    before, after, diffrax_loaded = _fresh_interpreter(code)
    assert before == 0 and after >= 1
    assert not diffrax_loaded
    # the solver names `simulate` validates against are the steppers `solvers` provides
    from gearjax.model.simulate import SOLVER_NAMES, SOLVERS

    assert tuple(SOLVERS) == SOLVER_NAMES
