"""Batch sweeps over gearbox parameters and operating conditions.

`sweep(gearbox, op, grid={...})` (a cartesian grid) or `sweep(gearbox, op, points=[...])`
(a list of points) simulates every point and reads its mesh lines, in chunks of `chunk`
points. Each chunk is one `jax.vmap` batch of one compiled function: the function is
traced once per sweep whatever the number of chunks (the last chunk is padded to the
chunk size; `Sweep.traces` counts the traces, tested).

Swept parameters: any that the parameter registry marks as traced
(`gearjax.parameters.traced()`, `gearjax parameters` on the command line), by its
registry name and in its unit, validated against its bounds before anything runs; for
example `wear_ratio_1`, `breakage_severity_1`, `speed_rpm`, `mesh_damping_ratio` (both
stages), `stiffness_density_n_per_mm_um_2`, `bearing_stiffness_scale`. One category:
`oil_grade` takes grade names (`VG100EP`, `VG320EP`, `VG650EP`, `VG1000EP`; thesis Table
4-5), each standing for its two viscosities and its density (`CATEGORIES`), which are
swept as those three traced parameters; the Dataset has the names as the dimension's
labels and the three values as coordinates along it. The pressure-viscosity coefficient
follows the grade through its correlation unless the gearbox gives one.

Results are an `xarray.Dataset` (`harmonic_amplitude`, `sideband_amplitude`, `rms`,
`status` ok / diverged / max_steps), with the swept parameters as dimensions (grid) or
as coordinates along `point` (list). A point whose simulation fails is recorded as
failed (amplitudes NaN) and does not stop the sweep.

Nothing is lost: with `out` given, each finished chunk is written at once to
`<out>.parts/` (atomically: write, then rename), an interrupted sweep (Ctrl-C, a killed
process) is resumed with `resume=True` from the chunks on disk, and the assembled Dataset
is written to `out` (NetCDF, `.nc`, or Zarr, `.zarr`) with the gearbox file and the
package version as attributes; the parts are removed once it is written.

Memory: a chunk holds, per point, the saved trajectory of `simulate` (18 positions, 18
velocities, 18 accelerations and the sensor at fs = 1/(4 dt)): about
`(settle + duration) / (4 dt) * 56 * 8` bytes, 3.2 MiB per point at the CLI defaults
(0.05 s + 0.1 s, dt = 5 us), plus the solver's working state;
`memory_per_point(settings)` gives the estimate and the default chunk (`default_chunk`,
64 points at the defaults) keeps three times that under 1 GiB. Measured: a sweep in
chunks of 16 peaks at 1.0 GiB resident for the whole process, JAX runtime included
(benchmarks/sweep_throughput.py).

Scale-out: `client=` a `dask.distributed.Client` (a `LocalCluster`, an existing scheduler,
or `dask_jobqueue` on an HPC batch system) sends chunks to the workers, each running the
same vmapped function (compiled once per worker); chunks are written as they come back.
Start the workers with one thread each and call `pin_workers(client)` before the first
sweep, so that each worker's XLA runs on its own core. On one machine with several JAX
devices, chunks are spread over the devices.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
import shutil
import uuid
import warnings
import zipfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import parameters
from .._progress import progress_bar
from ..model.faults import gearbox_sideband_shafts
from ..model.friction import OIL_GRADES, oil_grade_key
from ..model.simulate import Settings, Status, simulate
from ..signal.spectrum import mesh_lines, rms


class SweepError(ValueError):
    """A sweep specification or output path is invalid."""


def memory_per_point(settings: Settings) -> float:
    """Estimated bytes of one point's saved trajectory (module docstring)."""
    n = (settings.settle + settings.duration) * settings.sample_rate
    return n * 56 * 8


def default_chunk(settings: Settings, budget_bytes: float = 2**30) -> int:
    """Largest power of two <= 128 whose chunk stays under `budget_bytes` (3x the saved
    trajectory for the solver's working copies)."""
    c = 128
    while c > 1 and 3 * c * memory_per_point(settings) > budget_bytes:
        c //= 2
    return c


def _parameter(name) -> parameters.Parameter:
    try:
        p = parameters.get(name)
    except ValueError as e:
        raise SweepError(str(e)) from None
    if not p.traced:
        raise SweepError(f"{name} cannot be swept: it is fixed when the gearbox is built ({p.description}); change it "
                         "in the gearbox file or with --set, or sweep a parameter that `gearjax parameters` marks "
                         "for sweeps")
    return p


# A category: a sweep name whose values are labels, each standing for values of traced
# parameters: their registry names, the table {label: values in the registry's units} and
# the function that turns a user's label into a key of the table (ValueError if none).
CATEGORIES = {
    "oil_grade": (("oil_viscosity_40c_cst", "oil_viscosity_100c_cst", "oil_density_15c_kg_per_l"),
                  OIL_GRADES, oil_grade_key),
}


def _category(name, labels):
    """`(labels, values (n, k))` of category `name` for the given labels, each normalised by
    the category's key function. **Raises** `SweepError` for an unknown label."""
    _, table, key = CATEGORIES[name]
    labels = [labels] if isinstance(labels, str) else list(labels)
    if not labels:
        raise SweepError(f"{name}: needs at least one value")
    try:
        out = [key(lab) for lab in labels]
    except ValueError as e:
        raise SweepError(f"{name}: {e}") from None
    return out, np.array([table[k] for k in out], dtype=float)


def _check_names(names):
    """A category and one of the parameters it sets cannot be swept together."""
    for c, (cols, *_) in CATEGORIES.items():
        both = [n for n in cols if c in names and n in names]
        if both:
            raise SweepError(f"{c} sets {', '.join(both)}: sweep either the category or those parameters, not both")


def _check_values(name, values):
    p = _parameter(name)
    v = np.atleast_1d(np.asarray(values, dtype=float))
    if v.ndim != 1 or v.size == 0:
        raise SweepError(f"{name}: needs at least one value, got {values!r}")
    try:
        return p.check(v)
    except ValueError as e:
        raise SweepError(str(e)) from None


def parse_range(text: str, name: str = "value") -> np.ndarray:
    """`start:stop:num` (num values from start to stop inclusive, like `numpy.linspace`)
    or a comma-separated list `a,b,c`."""
    text = text.strip()

    def num(x):
        try:
            return float(x)
        except ValueError:
            raise SweepError(f"{name} = {text!r}: {x!r} is not a number; give a list a,b,c or a range START:STOP:NUM") \
                from None

    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise SweepError(f"{name} = {text!r}: a range reads START:STOP:NUM, e.g. 0:0.1:11")
        a, b, n = num(parts[0]), num(parts[1]), parts[2].strip()
        if not n.isdigit() or int(n) < 1:
            raise SweepError(f"{name} = {text!r}: NUM = {n!r} must be an integer >= 1")
        n = int(n)
        if n > 1 and not b > a:
            raise SweepError(f"{name} = {text!r}: the range is {'empty' if a == b else 'reversed'} (STOP must be "
                             "greater than START for NUM > 1)")
        return np.linspace(a, b, n)
    vals = [num(x) for x in text.split(",") if x.strip()]
    if not vals:
        raise SweepError(f"{name} = {text!r}: empty list")
    return np.array(vals)


def parse_grid(items) -> dict:
    """`{name: values}` from the command line's `NAME=RANGE` strings (`parse_range`)."""
    grid = {}
    for text in items:
        if "=" not in text:
            raise SweepError(f"--grid {text!r}: needs NAME=RANGE, e.g. wear_ratio_1=0:0.1:11")
        name, rng = (x.strip() for x in text.split("=", 1))
        if name in CATEGORIES:
            grid[name] = _category(name, [x.strip() for x in rng.split(",") if x.strip()])[0]
            continue
        _parameter(name)
        grid[name] = parse_range(rng, name)
    return grid


@dataclasses.dataclass
class Plan:
    """What a sweep runs: the traced parameter `names`, the `values` (n_points, n_params)
    in human units, the `grid` axes (None for a list of points; a category's axis holds its
    labels), the settings, and per category swept `labels` {name: (labels per axis value
    or per point, its parameter names)}."""

    names: tuple
    values: np.ndarray
    grid: dict | None
    settings: Settings
    labels: dict = dataclasses.field(default_factory=dict)

    def __len__(self):
        return len(self.values)


def plan(grid: dict | None = None, points: list | None = None, settings: Settings = Settings()) -> Plan:
    """Validate a grid {name: values} or a list of points [{name: value}, ...]."""
    if (grid is None) == (points is None):
        raise SweepError("give either grid={name: values} or points=[{name: value}, ...]")
    if grid is not None:
        if not grid:
            raise SweepError("the grid has no parameters")
        _check_names(tuple(grid))
        axes, blocks, labels = {}, [], {}
        for n, v in grid.items():
            if n in CATEGORIES:
                labs, vals = _category(n, v)
                axes[n] = np.array(labs)
                labels[n] = (tuple(labs), CATEGORIES[n][0])
                blocks.append((CATEGORIES[n][0], vals))
            else:
                axes[n] = _check_values(n, v)
                blocks.append(((n,), axes[n][:, None]))
        names = tuple(c for cols, _ in blocks for c in cols)
        rows = [np.concatenate([blocks[j][1][i] for j, i in enumerate(idx)])
                for idx in itertools.product(*(range(len(b[1])) for b in blocks))]
        return Plan(names, np.array(rows, dtype=float), axes, settings, labels)
    if not points:
        raise SweepError("the point list is empty")
    keys = tuple(points[0])
    for k, p in enumerate(points):
        if tuple(p) != keys:
            raise SweepError(f"point {k}: has parameters {sorted(p)}, point 0 has {sorted(keys)}; all points need the "
                             "same parameters")
    _check_names(keys)
    cols, labels = {}, {}
    for n in keys:
        if n in CATEGORIES:
            labs, vals = _category(n, [p[n] for p in points])
            labels[n] = (tuple(labs), CATEGORIES[n][0])
            cols.update({c: vals[:, j] for j, c in enumerate(CATEGORIES[n][0])})
        else:
            cols[n] = _check_values(n, [p[n] for p in points])
    names = tuple(cols)
    return Plan(names, np.stack([cols[n] for n in names], axis=1), None, settings, labels)


class Runner:
    """The compiled per-chunk function of a sweep: `runner(values (chunk, n_params))` ->
    dict of numpy arrays. `traces` counts how often it was traced."""

    def __init__(self, gearbox, op, names, settings: Settings):
        self.traces = 0
        self.names, self.settings = tuple(names), settings
        s = settings
        hs, sbs = tuple(range(1, s.harmonics + 1)), tuple(range(1, s.sidebands + 1))
        shafts = gearbox_sideband_shafts(gearbox)
        for n in self.names:
            _parameter(n)

        def one(v):
            g, o = parameters.apply(gearbox, op, dict(zip(self.names, v)))
            # the fused equations of motion, the faster form under vmap (benchmarks/README.md)
            r = simulate(g, o, duration=s.duration, settle=s.settle, dt=s.dt, fs=s.fs, throw=False, form="fused",
                         sensor_filter=s.sensor_filter)
            ml = mesh_lines(r, harmonics=hs, sidebands=sbs, sideband_shafts=shafts)
            return ml.harmonics, ml.sidebands, rms(r.sensor), r.status

        def batch(values):
            self.traces += 1
            return jax.vmap(one)(values)

        self._fn = jax.jit(batch)

    def __call__(self, values, device=None):
        x = jnp.asarray(values, dtype=float)
        if device is not None:
            x = jax.device_put(x, device)
        return self._fn(x)


def _to_numpy(out):
    h, sb, r, st = (np.asarray(a) for a in out)
    bad = st != 0
    h, sb, r = h.copy(), sb.copy(), r.copy()
    h[bad], sb[bad], r[bad] = np.nan, np.nan, np.nan
    return {"harmonic_amplitude": h, "sideband_amplitude": sb, "rms": r, "status": st.astype(np.int8)}


# one runner per (process, spec): Dask workers reuse it across chunks
_RUNNERS: dict = {}


def _remote_chunk(key, gearbox, op, names, settings, values):
    if key not in _RUNNERS:
        _RUNNERS[key] = Runner(gearbox, op, names, settings)
    return _to_numpy(_RUNNERS[key](values))


def _runner_key(gearbox, op, names, settings, chunk: int) -> str:
    """What fixes the compiled function (not the swept values)."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((gearbox, op)):
        h.update(np.asarray(leaf, dtype=float).tobytes())
    h.update(str(jax.tree_util.tree_structure((gearbox, op))).encode())
    s = dataclasses.asdict(settings)
    s["sensor_filter"] = settings.resolved_sensor_filter  # "auto" and what it resolves to run the same
    for k, default in (("fs", None), ("sensor_filter", "none")):  # the key a store had before these
        if s[k] == default:  # settings existed (fs None, point samples), so such a store resumes
            del s[k]
    h.update(json.dumps([list(names), s, chunk]).encode())
    return h.hexdigest()[:16]


def _spec_key(gearbox, op, p: Plan, chunk: int) -> str:
    h = hashlib.sha256(_runner_key(gearbox, op, p.names, p.settings, chunk).encode())
    h.update(np.ascontiguousarray(p.values).tobytes())
    return h.hexdigest()[:16]


def warm_up(client, gearbox, op, names, settings: Settings = Settings(), chunk: int | None = None):
    """Compile the chunk function on every worker of `client` now (each worker compiles
    once per gearbox, parameter names, settings and chunk size; later sweeps reuse it)."""
    chunk = default_chunk(settings) if chunk is None else int(chunk)
    names = tuple(names)
    key = _runner_key(gearbox, op, names, settings, chunk)
    start = np.array([float(_parameter(n).value(gearbox, op)) for n in names])  # any valid value compiles it
    values = np.repeat(start[None, :], chunk, axis=0)

    def job(dask_worker=None):
        _remote_chunk(key, gearbox, op, names, settings, values)
        return True

    return client.run(job)


def _atomic_savez(path: Path, **arrays):
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def sweep(gearbox, op, grid: dict | None = None, points: list | None = None, settings: Settings = Settings(),
          chunk: int | None = None, out=None, resume: bool = False, overwrite: bool = False, client=None,
          progress: bool = True, gearbox_file: str | None = None, runner: Runner | None = None):
    """Run a sweep (module docstring) and return its `xarray.Dataset`.

    **Arguments:** `gearbox`, `op` the base model; `grid` {name: values} (cartesian) or
    `points` [{name: value}, ...]; `settings` (`Settings`); `chunk` points per vmapped
    batch (default `default_chunk`); `out` NetCDF/Zarr path (chunks saved as they finish
    in `<out>.parts/`); `resume` continue an interrupted sweep of the same spec;
    `overwrite` replace an existing `out`; `client` a `dask.distributed.Client`;
    `gearbox_file` path of the gearbox file (its text is stored as an attribute);
    `runner` a `Runner` to reuse (no new trace).
    """
    p = plan(grid, points, settings)
    for i, n in enumerate(p.names):  # a macro-geometry value must keep within the tracked contact pairs
        try:
            parameters.check_geometry_values(gearbox, n, np.unique(p.values[:, i]))
        except ValueError as e:
            raise SweepError(str(e)) from None
    if chunk is None:
        chunk = default_chunk(settings)
    if not (isinstance(chunk, (int, np.integer)) and chunk >= 1):
        raise SweepError(f"chunk = {chunk!r}: must be an integer >= 1 (points per vmapped batch)")
    chunk = int(min(chunk, len(p)))
    n_chunks = -(-len(p) // chunk)
    key = _spec_key(gearbox, op, p, chunk)
    parts = None
    if out is not None:
        out = Path(out)
        if out.suffix not in (".nc", ".zarr"):
            raise SweepError(f"out = {str(out)!r}: use a .nc (NetCDF) or .zarr path")
        if out.exists() and not overwrite:
            raise SweepError(f"out = {str(out)!r} exists: pass overwrite (CLI --overwrite) to replace it")
        parts = out.with_name(out.name + ".parts")
        spec_file = parts / "spec.json"
        if parts.exists():
            if not resume:
                raise SweepError(f"{parts} holds the chunks of an unfinished sweep: pass resume (CLI --resume) to "
                                 "continue it, or delete the folder to start again")
            old = json.loads(spec_file.read_text()).get("key") if spec_file.exists() else None
            if old != key:
                raise SweepError(f"{parts} belongs to a different sweep (other parameters, values, settings, chunk or "
                                 "gearbox): resume needs exactly the same command; delete the folder to start again")
        created = not parts.exists()
        parts.mkdir(parents=True, exist_ok=True)
        spec_file.write_text(json.dumps({"key": key, "names": p.names, "n_points": len(p), "chunk": chunk}))

    results: dict = {}
    if parts is not None:
        for k in range(n_chunks):
            f = parts / f"chunk_{k:06d}.npz"
            if f.exists():
                try:
                    with np.load(f) as z:
                        results[k] = {n: z[n] for n in z.files}
                except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
                    # chunks are written atomically, so this file was damaged afterwards
                    warnings.warn(f"{f}: cannot read this finished chunk ({e}); it is computed again", stacklevel=2)
                    f.unlink()
                    results.pop(k, None)
    todo = [k for k in range(n_chunks) if k not in results]

    def chunk_values(k):
        v = p.values[k * chunk:(k + 1) * chunk]
        if len(v) < chunk:  # pad: the same shape every chunk, so no retrace
            v = np.concatenate([v, np.repeat(v[-1:], chunk - len(v), axis=0)])
        return v

    def done(k, res):
        if parts is not None:
            _atomic_savez(parts / f"chunk_{k:06d}.npz", **res)
        results[k] = res

    bar = progress_bar(progress, n_chunks, "sweep chunks", initial=len(results))
    try:
        if client is not None:
            from distributed import as_completed

            # Keys unique to this call: with content-hashed keys a second sweep of the same
            # gearbox on one client reused the first one's scattered data while the
            # scheduler was releasing it ("lost dependencies"; 4 of 6 repeated sweeps failed)
            gb_f, op_f = client.scatter([gearbox, op], broadcast=True, hash=False)
            rkey = _runner_key(gearbox, op, p.names, settings, chunk)
            call = uuid.uuid4().hex[:8]
            futs = {client.submit(_remote_chunk, rkey, gb_f, op_f, p.names, settings, chunk_values(k),
                                  key=f"gearjax-sweep-{key}-{call}-{k}", pure=False): k for k in todo}
            for fut in as_completed(futs):
                done(futs[fut], fut.result())
                bar.update(1)
        else:
            run = runner if runner is not None else Runner(gearbox, op, p.names, settings)
            devices = jax.local_devices()
            for i in range(0, len(todo), len(devices)):
                group = todo[i:i + len(devices)]
                outs = [run(chunk_values(k), devices[j] if len(devices) > 1 else None) for j, k in enumerate(group)]
                for k, o in zip(group, outs):
                    done(k, _to_numpy(o))
                    bar.update(1)
    except KeyboardInterrupt:
        bar.close()
        if parts is not None:
            warnings.warn(f"sweep interrupted: {len(results)} of {n_chunks} chunks are saved in {parts}; run the same "
                          "command with resume (CLI --resume) to finish it", stacklevel=2)
        raise
    except BaseException:
        bar.close()
        # a sweep that fails before it finishes any chunk leaves no folder behind to block
        # the corrected command; finished chunks stay for --resume
        if parts is not None and created and not any(parts.glob("chunk_*.npz")):
            shutil.rmtree(parts, ignore_errors=True)
        raise
    bar.close()
    ds = _dataset(p, results, n_chunks, chunk, gearbox_file)
    ds.attrs["ran_on"] = (f"dask cluster ({len(client.scheduler_info().get('workers', {}))} workers)"
                          if client is not None else f"{len(jax.local_devices())} local JAX device(s)")
    if out is not None:
        if out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        if out.suffix == ".zarr":
            ds.to_zarr(out)
        else:
            ds.to_netcdf(out)
        shutil.rmtree(parts)
    return ds


def _dataset(p: Plan, results, n_chunks, chunk, gearbox_file):
    import xarray as xr

    from .. import __version__

    cat = {n: np.concatenate([results[k][n] for k in range(n_chunks)])[:len(p)] for n in results[0]}
    s = p.settings
    extra = {"harmonic_amplitude": ("stage", "harmonic"), "sideband_amplitude": ("stage", "harmonic", "order", "side"),
             "rms": (), "status": ()}
    coords = {"stage": [1, 2], "harmonic": np.arange(1, s.harmonics + 1), "order": np.arange(1, s.sidebands + 1),
              "side": ["lower", "upper"]}
    if p.grid is not None:
        shape = tuple(len(v) for v in p.grid.values())
        dims = tuple(p.grid)
        coords.update({n: v for n, v in p.grid.items()})
        for c, (labs, cols) in p.labels.items():  # a category's values, along its axis
            _, vals = _category(c, labs)
            coords.update({n: (c, vals[:, j]) for j, n in enumerate(cols)})
    else:
        shape, dims = (len(p),), ("point",)
        coords["point"] = np.arange(len(p))
        coords.update({n: ("point", p.values[:, i]) for i, n in enumerate(p.names)})
        coords.update({c: ("point", np.array(labs)) for c, (labs, _) in p.labels.items()})
    data = {n: (dims + extra[n], cat[n].reshape(shape + cat[n].shape[1:])) for n in cat}
    ds = xr.Dataset(data, coords=coords)
    for n in p.names:
        ds[n].attrs.update(units=parameters.get(n).unit, long_name=parameters.get(n).description)
    for c in p.labels:
        ds[c].attrs.update(long_name=parameters.get(c).description)
    ds["harmonic_amplitude"].attrs.update(units="m/s^2 (sensor units)", long_name="mesh-harmonic amplitude")
    ds["sideband_amplitude"].attrs.update(units="m/s^2 (sensor units)", long_name="sideband amplitude i f_m -+ k f_r")
    ds["rms"].attrs.update(units="m/s^2 (sensor units)", long_name="RMS of the sensor signal")
    ds["status"].attrs.update(long_name="simulation status", flag_values=[int(c) for c in Status],
                                flag_meanings=" ".join(c.name for c in Status))
    text = "embedded default (thesis gearbox)"
    if gearbox_file is not None:
        text = Path(gearbox_file).read_text()
    ds.attrs.update(gearjax_version=__version__, gearbox_file=text, chunk=chunk,
                    settings=json.dumps(dataclasses.asdict(s)), swept=" ".join(p.grid or p.names))
    return ds
