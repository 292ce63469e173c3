"""Sweeps: vmap against a loop, no retracing, failed points, resume after a kill,
Dask against local, errors, the CLI."""

import dataclasses
import hashlib
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import gearjax as gj
from gearjax.model.simulate import Settings
from gearjax.workflows.runtime import pin_workers
from gearjax.workflows.sweep import Runner, SweepError, parse_range, sweep

xr = pytest.importorskip("xarray")
S = Settings(duration=0.02, settle=0.01)  # short runs: the sweep machinery, not the physics, is under test


def test_vmap_sweep_equals_a_loop_and_traces_once(thesis):
    gb, op = thesis
    grid = {"wear_ratio_1": [0.0, 0.06], "speed_rpm": [1200.0, 1485.0]}
    run = Runner(gb, op, tuple(grid), S)
    ds = sweep(gb, op, grid=grid, settings=S, chunk=3, runner=run, progress=False)  # 2 chunks, the last padded
    assert run.traces == 1
    assert ds.harmonic_amplitude.dims == ("wear_ratio_1", "speed_rpm", "stage", "harmonic")
    for w in grid["wear_ratio_1"]:
        for sp in grid["speed_rpm"]:
            r = gj.simulate(gj.with_wear(gb, w), gj.OperatingPoint.from_human(sp, 316.0, 60.0), duration=S.duration,
                            settle=S.settle, dt=S.dt)
            ml = gj.mesh_lines(r)
            got = ds.sel(wear_ratio_1=w, speed_rpm=sp)
            np.testing.assert_allclose(got.harmonic_amplitude.values, np.asarray(ml.harmonics), rtol=1e-9)
            np.testing.assert_allclose(got.sideband_amplitude.values, np.asarray(ml.sidebands), rtol=1e-9)
            np.testing.assert_allclose(float(got.rms), float(gj.rms(r.sensor)), rtol=1e-9)
    # a second sweep of the same shape reuses the compiled function
    sweep(gb, op, grid={"wear_ratio_1": [0.01, 0.02], "speed_rpm": [1300.0, 1400.0]}, settings=S, chunk=3, runner=run,
          progress=False)
    assert run.traces == 1


def test_a_failed_point_is_recorded_and_the_sweep_goes_on(thesis):
    """1000 N/(mm um) puts the stage-2 mesh mode beyond the RK4 stability limit at dt = 5 us."""
    gb, op = thesis
    ds = sweep(gb, op, points=[{"stiffness_density_n_per_mm_um_2": 20.0}, {"stiffness_density_n_per_mm_um_2": 1000.0}], settings=S, chunk=2, progress=False)
    assert list(ds.status.values) == [0, 1]
    assert np.all(np.isfinite(ds.harmonic_amplitude.values[0]))
    assert np.all(np.isnan(ds.harmonic_amplitude.values[1]))
    assert ds.status.attrs["flag_meanings"] == "ok diverged max_steps invalid_input"


def _cli(*args):
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(Path(__file__).resolve().parent.parent / ".jax_cache"),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1")
    return [sys.executable, "-m", "gearjax.cli", *args], env


@pytest.mark.slow
def test_resume_after_a_kill_equals_an_uninterrupted_run(thesis, tmp_path):
    gb, op = thesis
    out = tmp_path / "sweep.nc"
    parts = tmp_path / "sweep.nc.parts"
    args = ("sweep", "--grid", "wear_ratio_1=0:0.1:16", "--chunk", "1", "--out", str(out), "--duration", str(S.duration),
            "--settle", str(S.settle), "--no-progress")
    cmd, env = _cli(*args)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.time()
    while not (parts / "chunk_000002.npz").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < 300
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_saved = len(list(parts.glob("chunk_*.npz")))
    assert not out.exists() and 3 <= n_saved < 16
    # without --resume the unfinished sweep is refused
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode != 0 and "pass resume (CLI --resume)" in r.stderr
    r = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert not parts.exists()
    resumed = xr.load_dataset(out)
    full = sweep(gb, op, grid={"wear_ratio_1": np.linspace(0, 0.1, 16)}, settings=S, chunk=1, progress=False)
    xr.testing.assert_identical(resumed.drop_attrs(), full.drop_attrs())
    assert resumed.attrs["gearjax_version"] == gj.__version__


@pytest.mark.slow
def test_dask_local_cluster_equals_local(thesis, tmp_path):
    distributed = pytest.importorskip("distributed")
    gb, op = thesis
    grid = {"wear_ratio_1": [0.0, 0.03, 0.06, 0.09]}
    local = sweep(gb, op, grid=grid, settings=S, chunk=1, progress=False)
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".jax_cache"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        client.wait_for_workers(2)
        pinned = pin_workers(client)  # before the workers' first JAX computation
        cores = sorted(os.sched_getaffinity(0))
        assert all(len(c) == 1 for c in pinned.values())
        assert sorted(c[0] for c in pinned.values()) == (cores[:2] if len(cores) >= 2 else cores * 2)
        remote = sweep(gb, op, grid=grid, settings=S, chunk=1, client=client, out=tmp_path / "d.nc", progress=False)
        # the same sweep again on the same client: with content-hashed scatter keys the
        # repeats lost their scattered gearbox ("lost dependencies") in 4 of 6 tries
        for _ in range(4):
            again = sweep(gb, op, grid=grid, settings=S, chunk=1, client=client, progress=False)
            xr.testing.assert_allclose(again, remote, rtol=0, atol=0)
        with pytest.raises(RuntimeError, match="has already started"):
            pin_workers(client)  # too late now: their thread pools are sized
    xr.testing.assert_allclose(remote, local, rtol=1e-12, atol=0)
    assert xr.load_dataset(tmp_path / "d.nc").identical(remote)


def test_sweep_reads_its_lines_at_the_settings_sample_rate(thesis):
    """`Settings.fs`: a sweep point point-sampled at 200 kHz (1/dt) reads the lines that
    `simulate(..., fs=2e5)` and `mesh_lines` give; point-sampled at the default 50 kHz the
    stage-2 3x line differs (a mesh harmonic folds next to it), not with the default sensor
    (`sensor_filter="auto"`, here "sinc2"), whose sweep reads what
    `simulate(sensor_filter="sinc2")` gives; a bad rate is named; point-sampled settings
    at the default rate keep the key of older stores, and the default's key is sinc2's."""
    gb, op = thesis
    fast = Settings(duration=S.duration, settle=S.settle, fs=2e5, sensor_filter="none")
    assert fast.sample_rate == 2e5 and S.sample_rate == pytest.approx(5e4, rel=1e-14)
    ds = sweep(gb, op, points=[{"wear_ratio_1": 0.0}], settings=fast, progress=False)
    r = gj.simulate(gb, op, duration=S.duration, settle=S.settle, fs=2e5, sensor_filter="none")
    want = np.asarray(gj.mesh_lines(r).harmonics)
    got = ds.harmonic_amplitude.values[0]
    np.testing.assert_allclose(got, want, rtol=1e-9)
    slow = np.asarray(gj.mesh_lines(gj.simulate(gb, op, duration=S.duration, settle=S.settle,
                                                sensor_filter="none")).harmonics)
    assert abs(slow[1, 2] / want[1, 2] - 1) > 1e-3
    # the default sensor at the default rate is sinc2's: what simulate gives, and the 200 kHz lines
    assert S.sensor_filter == "auto" and S.resolved_sensor_filter == "sinc2"
    got = sweep(gb, op, points=[{"wear_ratio_1": 0.0}], settings=S, progress=False).harmonic_amplitude.values[0]
    r = gj.simulate(gb, op, duration=S.duration, settle=S.settle, sensor_filter="sinc2")
    np.testing.assert_allclose(got, np.asarray(gj.mesh_lines(r).harmonics), rtol=1e-9)
    # the folded line reads as at 200 kHz (1.2e-4 apart here; point sampling: over 1e-3, above)
    assert abs(got[1, 2] / want[1, 2] - 1) < 5e-4
    with pytest.raises(ValueError, match="Settings.fs = -1.0 Hz is not allowed: it must be a finite number > 0"):
        Settings(fs=-1.0)
    # a store made before these settings existed (point samples at the default rate) resumes:
    # then they are not in the key; the default ("auto", resolved to sinc2) has sinc2's key
    from gearjax.workflows.sweep import _runner_key
    point = dataclasses.replace(S, sensor_filter="none")
    flt = dataclasses.replace(S, sensor_filter="sinc2")
    key = {k: _runner_key(gb, op, ["wear_ratio_1"], x, 4) for k, x in (("auto", S), ("none", point), ("sinc2", flt))}
    assert key["auto"] == key["sinc2"] != key["none"]
    legacy = {k: v for k, v in dataclasses.asdict(S).items() if k not in ("fs", "sensor_filter")}
    assert key["none"] == _legacy_key(gb, op, ["wear_ratio_1"], legacy, 4)


def _legacy_key(gearbox, op, names, s, chunk):
    """The runner key as it was computed before `Settings.fs` and `Settings.sensor_filter`."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((gearbox, op)):
        h.update(np.asarray(leaf, dtype=float).tobytes())
    h.update(str(jax.tree_util.tree_structure((gearbox, op))).encode())
    h.update(json.dumps([list(names), s, chunk]).encode())
    return h.hexdigest()[:16]


def test_sweep_errors(thesis, tmp_path):
    gb, op = thesis
    with pytest.raises(SweepError, match="the range is reversed"):
        parse_range("0.1:0:11", "wear_ratio_1")
    with pytest.raises(SweepError, match="the range is empty"):
        parse_range("0.1:0.1:3", "wear_ratio_1")
    with pytest.raises(SweepError, match="NUM = '0' must be an integer >= 1"):
        parse_range("0:0.1:0", "wear_ratio_1")
    with pytest.raises(SweepError, match="is not a number"):
        parse_range("a,b", "--speed-rpm")
    np.testing.assert_allclose(parse_range("0:0.1:11"), np.linspace(0, 0.1, 11))
    np.testing.assert_allclose(parse_range("1000,1460"), [1000, 1460])
    with pytest.raises(SweepError, match="unknown parameter 'tooth_count'"):
        sweep(gb, op, grid={"tooth_count": [1, 2]}, settings=S)
    with pytest.raises(SweepError, match="teeth_pinion_1 cannot be swept: it is fixed when the gearbox is built"):
        sweep(gb, op, grid={"teeth_pinion_1": [20, 21]}, settings=S)
    with pytest.raises(SweepError, match=r"wear_ratio_1 = 1.5 is not allowed: it must lie in \[0, 1\)"):
        sweep(gb, op, grid={"wear_ratio_1": [0.0, 1.5]}, settings=S)
    with pytest.raises(SweepError, match="chunk = 0: must be an integer >= 1"):
        sweep(gb, op, grid={"wear_ratio_1": [0.0]}, settings=S, chunk=0)
    with pytest.raises(SweepError, match="needs at least one value"):
        sweep(gb, op, grid={"wear_ratio_1": []}, settings=S)
    with pytest.raises(SweepError, match="point 1: has parameters"):
        sweep(gb, op, points=[{"wear_ratio_1": 0.0}, {"speed_rpm": 1000.0}], settings=S)
    existing = tmp_path / "x.nc"
    existing.write_text("")
    with pytest.raises(SweepError, match="exists: pass overwrite"):
        sweep(gb, op, grid={"wear_ratio_1": [0.0]}, settings=S, out=existing)
    with pytest.raises(SweepError, match="use a .nc"):
        sweep(gb, op, grid={"wear_ratio_1": [0.0]}, settings=S, out=tmp_path / "x.csv")
    # a resume with another spec is refused
    parts = tmp_path / "y.nc.parts"
    parts.mkdir()
    (parts / "spec.json").write_text('{"key": "something else"}')
    with pytest.raises(SweepError, match="belongs to a different sweep"):
        sweep(gb, op, grid={"wear_ratio_1": [0.0]}, settings=S, out=tmp_path / "y.nc", resume=True)
    cmd, env = _cli("sweep", "--out", str(tmp_path / "z.nc"))
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode != 0 and "nothing to sweep" in r.stderr
    # the CLI's cluster options, checked before any cluster starts
    from gearjax.cli import _dask_client

    for kw, msg in [(dict(scheduler="tcp://h:8786", workers=2, pin=False), "give one of them"),
                    (dict(scheduler=None, workers=None, pin=True), "--pin-workers pins the workers of --scheduler"),
                    (dict(scheduler=None, workers=0, pin=False), "--workers 0 is not allowed: it must be an integer"),
                    (dict(scheduler=None, workers=-3, pin=True), "--pin-workers")]:
        with pytest.raises(SweepError, match=msg), _dask_client(**kw):
            pass
    with _dask_client(None, None, False) as client:
        assert client is None


@pytest.mark.slow
def test_cli_sweep_and_plot(tmp_path):
    out = tmp_path / "s.nc"
    cmd, env = _cli("sweep", "--grid", "wear_ratio_1=0:0.1:3", "--grid", "speed_rpm=1200,1485", "--out", str(out), "--duration",
                    "0.02", "--settle", "0.01", "--no-progress")
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "6 points" in r.stdout
    ds = xr.load_dataset(out)
    assert ds.harmonic_amplitude.shape == (3, 2, 2, 3)
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode != 0 and "exists: pass overwrite" in r.stderr
    r = subprocess.run(cmd + ["--fs", "-5"], env=env, capture_output=True, text=True)
    assert r.returncode != 0 and "argument --fs: -5 is not allowed: it must be a finite number > 0 Hz" in r.stderr
    if importlib.util.find_spec("distributed") is not None:
        # the same sweep on a local cluster of two pinned single-threaded workers, 3 points per chunk
        out2 = tmp_path / "s2.nc"
        i = cmd.index("--out")
        r = subprocess.run(cmd[:i] + ["--out", str(out2), "--workers", "2", "--chunk", "3"] + cmd[i + 2:], env=env,
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        ds2 = xr.load_dataset(out2)
        assert ds2.attrs["ran_on"] == "dask cluster (2 workers)"
        xr.testing.assert_allclose(ds2.drop_attrs(), ds.drop_attrs(), rtol=1e-10, atol=0)
    cmd, env = _cli("sweep-plot", str(out), "--out", str(tmp_path / "f.png"))
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "f.png").stat().st_size > 10000


@pytest.mark.slow
def test_chunks_spread_over_several_devices(thesis, tmp_path):
    """With two (forced host) JAX devices the chunks alternate between them; same result."""
    gb, op = thesis
    code = ("import numpy as np, jax, gearjax as gj\n"
            "from gearjax.model.simulate import Settings\nfrom gearjax.workflows.sweep import sweep\n"
            "assert len(jax.local_devices()) == 2\n"
            "gb, op = gj.load_gearbox()\n"
            "ds = sweep(gb, op, grid={'wear_ratio_1': [0.0, 0.03, 0.06, 0.09]}, settings=Settings(duration=0.02, "
            "settle=0.01), chunk=1, progress=False, out=%r)\n" % str(tmp_path / "dev.nc"))
    cmd, env = _cli()
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    two = xr.load_dataset(tmp_path / "dev.nc")
    assert two.attrs["ran_on"] == "2 local JAX device(s)"
    one = sweep(gb, op, grid={"wear_ratio_1": [0.0, 0.03, 0.06, 0.09]}, settings=S, chunk=1, progress=False)
    xr.testing.assert_allclose(two.drop_attrs(), one.drop_attrs(), rtol=1e-12, atol=0)


class _FakeRunner:
    """Stands in for `Runner` where the sweep's bookkeeping, not the model, is under test:
    amplitudes a fixed function of the point's value; raises on the chunks in `fail`."""

    def __init__(self, fail=()):
        self.fail, self.calls = set(fail), 0

    def __call__(self, values, device=None):
        self.calls += 1
        if self.calls in self.fail:
            raise RuntimeError("a chunk failed")
        v = np.asarray(values)[:, 0]
        n = len(v)
        return (np.ones((n, 2, 3)) * v[:, None, None], np.ones((n, 2, 3, 1, 2)) * v[:, None, None, None, None], v,
                np.zeros(n, int))


def test_failures_keep_finished_chunks_and_leave_no_empty_parts_folder(thesis, tmp_path):
    """A sweep that fails before any chunk is finished leaves no OUT.parts to block the
    corrected command; one that fails later keeps its finished chunks for resume; a chunk
    file damaged on disk is named, computed again, and the result is the same."""
    gb, op = thesis
    grid = {"wear_ratio_1": [0.01, 0.02, 0.03]}
    out, parts = tmp_path / "s.nc", tmp_path / "s.nc.parts"
    kw = dict(grid=grid, settings=S, chunk=1, out=out, progress=False)
    with pytest.raises(RuntimeError, match="a chunk failed"):
        sweep(gb, op, runner=_FakeRunner(fail={1}), **kw)
    assert not parts.exists()
    with pytest.raises(RuntimeError, match="a chunk failed"):
        sweep(gb, op, runner=_FakeRunner(fail={3}), **kw)
    assert sorted(f.name for f in parts.glob("chunk_*.npz")) == ["chunk_000000.npz", "chunk_000001.npz"]
    (parts / "chunk_000000.npz").write_bytes(b"not a chunk")
    run = _FakeRunner()
    with pytest.warns(UserWarning, match=r"chunk_000000.npz: cannot read this finished chunk .*; it is computed again"):
        ds = sweep(gb, op, runner=run, resume=True, **kw)
    assert run.calls == 2  # chunks 0 (damaged) and 2; chunk 1 was kept
    assert not parts.exists() and out.exists()
    np.testing.assert_allclose(ds.rms.values, grid["wear_ratio_1"])


def test_oil_grade_is_swept_as_a_category(thesis, tmp_path):
    """`oil_grade` takes grade names; each point equals a simulation of the gearbox file
    loaded with that grade, the Dataset labels the axis by name and carries the grade's
    viscosities and density along it, a point list and the command line take it too, and
    an unknown name or a grade swept beside one of its own parameters is an error."""
    gb, op = thesis
    grid = {"oil_grade": ["VG100EP", "vg1000ep"], "speed_rpm": [1485.0]}
    ds = sweep(gb, op, grid=grid, settings=S, progress=False)
    assert ds.harmonic_amplitude.dims[:2] == ("oil_grade", "speed_rpm")
    assert list(ds.oil_grade.values) == ["VG100EP", "VG1000EP"]
    np.testing.assert_array_equal(ds.oil_viscosity_40c_cst.values, [100.0, 1000.0])
    np.testing.assert_array_equal(ds.oil_density_15c_kg_per_l.values, [0.885, 0.927])
    lines = {}
    for grade in ("VG100EP", "VG1000EP"):
        g, o = gj.load_gearbox(values={"oil_grade": grade})
        r = gj.simulate(g, o, duration=S.duration, settle=S.settle, dt=S.dt)
        lines[grade] = np.asarray(gj.mesh_lines(r).harmonics)
        np.testing.assert_allclose(ds.harmonic_amplitude.sel(oil_grade=grade, speed_rpm=1485.0).values, lines[grade],
                                   rtol=1e-9)
    assert np.max(np.abs(lines["VG1000EP"] / lines["VG100EP"] - 1)) > 1e-3  # the grade matters: not a no-op
    pts = sweep(gb, op, points=[{"oil_grade": "VG1000EP"}], settings=S, progress=False)
    assert list(pts.oil_grade.values) == ["VG1000EP"] and float(pts.oil_viscosity_100c_cst[0]) == 71.0
    np.testing.assert_allclose(pts.harmonic_amplitude.isel(point=0).values, lines["VG1000EP"], rtol=1e-9)
    with pytest.raises(SweepError, match="oil_grade: oil grade 'SAE30' is not known; known grades: VG100EP"):
        sweep(gb, op, grid={"oil_grade": ["SAE30"]}, settings=S, progress=False)
    with pytest.raises(SweepError, match="oil_grade sets oil_viscosity_40c_cst: sweep either"):
        sweep(gb, op, grid={"oil_grade": ["VG100EP"], "oil_viscosity_40c_cst": [90.0]}, settings=S, progress=False)
    out = tmp_path / "g.nc"
    cmd, env = _cli("sweep", "--grid", "oil_grade=VG320EP,VG650EP", "--out", str(out), "--duration", "0.02",
                    "--settle", "0.01", "--no-progress")
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    saved = xr.load_dataset(out)
    assert list(saved.oil_grade.values) == ["VG320EP", "VG650EP"]
    cmd, env = _cli("sweep-plot", str(out), "--out", str(tmp_path / "g.png"))
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
