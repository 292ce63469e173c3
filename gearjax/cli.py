"""Command line: argument parsing and calls into the library. Commands: `parameters`,
`geometry`, `simulate`, `modes`, `spectrum`, `calibrate`, `sweep`, `sweep-plot`."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
import warnings

from .workflows.reports import (
    calibration_report,
    format_lines,
    geometry_report,
    lines_report,
    mesh_report,
    modes_report,
)


def _fail(e) -> None:
    sys.exit(f"gearjax: error: {e}")


def _finite(obj):
    """`obj` with every NaN or infinite float replaced by None: JSON has no such numbers
    (Python would write `NaN` and `Infinity`, which other JSON readers reject)."""
    if isinstance(obj, float):
        return obj if obj == obj and abs(obj) != float("inf") else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _dumps(obj, indent=2) -> str:
    """Strict JSON of a report: non-finite numbers are null (`_finite`)."""
    return json.dumps(_finite(obj), indent=indent, allow_nan=False)


def _load(args):
    """The gearbox and operating point of `--config`, with `--set NAME=VALUE` and the
    operating-point flags written in as if the file said so."""
    from .files.gearbox_file import GearboxFileError, load_gearbox, parse_assignment

    try:
        values = dict(parse_assignment(a) for a in (getattr(args, "set", None) or []))
        for n in ("speed_rpm", "load_nm", "oil_temp_c") if args.command == "simulate" else ():
            if getattr(args, n, None) is not None:
                values[n] = getattr(args, n)
        for n in ("quality_grade", "error_seed"):  # both stages, as the bare stage key does
            if getattr(args, n, None) is not None:
                values[n] = getattr(args, n)
        return load_gearbox(args.config, values, allow_implausible=getattr(args, "allow_implausible", False))
    except GearboxFileError as e:
        _fail(e)


def cmd_parameters(args):
    from . import parameters

    rows = []
    for n, p in parameters.REGISTRY.items():
        where = None if p.key is None else (f"[[stage]] {p.key}" if p.section == "stage" else
                                            (p.key if p.section == "" else f"[{p.section}] {p.key}"))
        rows.append({"name": n, "unit": p.unit, "bounds": None if p.lo is None else p.bounds_text(),
                     "plausible": None if p.plausible is None else list(p.plausible), "file": where, "default": p.default, "sweep": p.traced, "fit": p.fit,
                     "description": p.description})
    if args.json:
        print(_dumps(rows, indent=1))
        return
    print(f"{'name':<36} {'unit':<10} {'bounds':<16} {'sweep':<5} {'fit':<6} file key")
    for r in rows:
        print(f"{r['name']:<36} {r['unit']:<10} {r['bounds'] or '':<16} {'yes' if r['sweep'] else '':<5} "
              f"{r['fit'] or '':<6} {r['file'] or '(none)'}")


def cmd_geometry(args):
    gb, _ = _load(args)
    rep = geometry_report(gb)
    if args.json:
        print(_dumps(rep, indent=2))
        return
    for j, st in enumerate(rep["stages"]):
        print(f"stage {j + 1}:")
        for k, v in st.items():
            print(f"  {k:20s} {v if not isinstance(v, float) else f'{v:.4f}'}")


SENSOR_FILTER_ARG = dict(
    choices=("auto", "none", "sinc2"), default="auto", dest="sensor_filter",
    help="how the sensor signal is sampled: sinc2 the triangular mean of the acceleration over +-1/fs, flat to 4e-6 "
    "up to fs/5, which takes what would fold below fs/10 38 dB down or more (63 dB below fs/40), at no extra cost "
    "(needs settle >= 5/fs); none point samples, where mesh harmonics above fs/2 fold onto the band; auto (default) "
    "sinc2 where settle >= 5/fs, else none")


def cmd_simulate(args):
    import math

    import equinox as eqx
    import jax
    import numpy as np

    from .model.dynamics import friction_model
    from .model.faults import gearbox_sideband_shafts
    from .model.simulate import SimulationError, simulate

    gb, op = _load(args)
    speed, load, temp = float(op.speed) * 60 / (2 * math.pi), float(op.load_torque), float(op.oil_temperature) - 273.15
    try:
        if args.friction is not None:
            gb = eqx.tree_at(lambda g: g.friction, gb, friction_model(args.friction, gb, op))
            if args.friction == "constant":
                print(f"gearjax: constant friction mu = {float(gb.friction.mu):.4f} (mean of EHL)", file=sys.stderr)
    except ValueError as e:
        _fail(e)
    # every float of the gearbox and the operating point as an array: a Python float is a
    # static value of the compiled programs, so each speed, load or stiffness would trace
    # and compile them again; as arrays, one program serves every value of the same shapes
    # (NumPy arrays: an eager JAX conversion would compile a small program)
    gb, op = jax.tree_util.tree_map(lambda x: np.asarray(x, dtype=float) if isinstance(x, float) else x, (gb, op))
    t0 = time.time()
    print(f"gearjax: simulating {args.settle + args.duration:g} s (settle {args.settle:g} s) at dt = {args.dt:g} s ...",
          file=sys.stderr)
    try:
        resp = simulate(gb, op, duration=args.duration, settle=args.settle, dt=args.dt, progress=not args.no_progress,
                        sensor_filter=args.sensor_filter)
    except (SimulationError, ValueError) as e:
        _fail(e)
    with warnings.catch_warnings(record=True) as caught:  # e.g. a record too short for a noise floor
        warnings.simplefilter("always")
        rep = mesh_report(resp, {"speed_rpm": speed, "load_nm": load, "oil_temp_c": temp}, gearbox_sideband_shafts(gb))
    rep["sensor_filter"] = resp.sensor_filter  # "auto" resolved: how the sensor was sampled
    for w in caught:
        print(f"gearjax: {w.message}", file=sys.stderr)
    from .model.dynamics import uses_errors

    c = None
    if uses_errors(gb):  # how often the teeth separate
        from .model.simulate import contact_summary

        c = contact_summary(gb, op, resp)
        rep["contact_loss"] = {k: [float(x) for x in v] for k, v in c.items()}
    print(f"gearjax: done in {time.time() - t0:.1f} s", file=sys.stderr)
    if args.json:
        print(_dumps(rep, indent=2))
        return
    print(f"operating point: {speed:g} rpm, {load:g} N m (output shaft), oil {temp:g} degC; "
          f"shaft frequencies {', '.join(f'{f:.3f}' for f in rep['shaft_frequency_hz'])} Hz")
    sampled = "sinc2-filtered" if resp.sensor_filter == "sinc2" else "point-sampled"
    print(format_lines(rep, f"the sensor signal, {sampled} at {resp.fs:g} Hz"))
    if c is not None:
        for j in range(2):
            print(f"stage {j + 1} teeth out of contact {100 * c['time_fraction'][j]:.1f} % of the time (mean "
                  f"{100 * c['mean_share_lost'][j]:.2f} %, at most {100 * c['max_share_lost'][j]:.1f} % of the "
                  "contact-line length)")


def cmd_modes(args):
    gb, op = _load(args)
    rep = modes_report(gb, op)
    if args.json:
        print(_dumps(rep, indent=2))
        return
    print("linear model at the mean mesh stiffness, no friction (thesis 5.10.1)")
    print(f"{'mode':>4} {'f (Hz)':>10} {'damping':>8}  dominant DOFs (kinetic-energy fraction)")
    for k, m in enumerate(rep["modes"]):
        dofs = ", ".join(f"{d['dof']} {d['energy_fraction']:.2f}" for d in m["dominant_dofs"])
        print(f"{k + 1:4d} {m['frequency_hz']:10.2f} {m['damping_ratio']:8.3f}  {dofs}")


def _number(lo=None, *, above: bool = False, integer: bool = False, unit: str = ""):
    """An argparse `type` that accepts a finite number (an integer with `integer`) of at
    least `lo` (more than `lo` with `above`), so a bad value stops the command before any
    work, with the flag, the value and what is allowed in the message."""
    what = "an integer" if integer else "a finite number"
    bound = "" if lo is None else f" {'>' if above else '>='} {lo:g}{(' ' + unit) if unit else ''}"

    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
        if not (v == v and abs(v) != float("inf")) or (lo is not None and (v <= lo if above else v < lo)):
            raise argparse.ArgumentTypeError(f"{text} is not allowed: it must be {what}{bound}")
        return v

    return parse


def _output(text: str) -> str:
    """An argparse `type` for an output file: its folder must exist and be writable, checked
    before any work (a fit's or a sweep's result is not lost at the end)."""
    import os
    from pathlib import Path

    folder = Path(text).expanduser().resolve().parent
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise argparse.ArgumentTypeError(f"{text}: the folder {folder} is not writable")
    return text


def _ratio(text: str) -> float:
    from fractions import Fraction

    try:
        v = float(Fraction(text))
    except (ValueError, ZeroDivisionError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a number or a fraction like 16/48") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: a speed ratio must be > 0")
    return v


def _index_or_name(text: str):
    """A column: an index counting from 0 or a name (a negative index would count from the
    end, which a recording's layout does not promise)."""
    if text.lstrip("-").isdigit():
        if text.startswith("-"):
            raise argparse.ArgumentTypeError(f"{text} is not allowed: a column index counts from 0 (or give its name)")
        return int(text)
    return text


def cmd_spectrum(args):
    from pathlib import Path

    from .files.recording import RecordingError, load_recording, spectrum_analysis
    from .workflows.plots import plot_lines

    try:
        if len(args.order_ratio or [1.0]) != len(args.teeth):
            raise ValueError(f"--order-ratio needs one value per --teeth value ({len(args.teeth)}): the speed of each "
                             f"stage's pinion shaft over the tachometer shaft, e.g. --teeth 16 24 --order-ratio 1 16/48")
        if (args.tach_channel is None) != (args.ppr is None):
            raise ValueError("--tach-channel and --ppr go together")
        if args.harmonics < 1:
            raise ValueError(f"--harmonics = {args.harmonics} must be >= 1")
        rec = load_recording(args.file, fs=args.fs, tach_channel=args.tach_channel, ppr=args.ppr,
                             channels=None if args.channel is None else [args.channel], member=args.member,
                             variable=args.variable)
        lines, fm, fr, spec, domain = spectrum_analysis(
            rec, 0, args.teeth, args.order_ratio or [1.0], args.harmonics, args.shaft_hz, args.revs_per_segment,
            args.segment_s)
    except (RecordingError, ValueError) as e:
        _fail(e)
    op = {"shaft_speed_rpm": float(fr[0] / (args.order_ratio or [1.0])[0] * 60), "channel": rec.names[0],
          "source": str(Path(args.file).name), "analysis": domain}
    rep = lines_report(lines, fm, fr, op, rec.units[0])
    if args.plot:
        try:
            plot_lines(args.plot, spec, rep, f"{Path(args.file).name}, channel {rec.names[0]}, "
                       f"{op['shaft_speed_rpm']:.1f} rpm ({domain}-domain analysis)")
        except ValueError as e:
            _fail(e)
        print(f"gearjax: saved {args.plot}", file=sys.stderr)
    if args.json:
        print(_dumps(rep, indent=2))
        return
    print(f"{rep['operating_point']['source']}, channel {rec.names[0]}: tachometer shaft {op['shaft_speed_rpm']:.2f} rpm "
          f"({domain}-domain analysis)")
    print(format_lines(rep, f"channel {rec.names[0]}"))


def _holdout(text):
    """`--holdout speed=40` or `load=High`: (key, value)."""
    key, _, value = (text or "").partition("=")
    key = key.strip()
    if key not in ("speed", "load") or not value.strip():
        raise ValueError(f"--holdout {text!r}: give speed=HZ (a nominal speed of the manifest) or load=CLASS")
    if key == "speed":
        try:
            return key, float(value)
        except ValueError:
            raise ValueError(f"--holdout {text!r}: speed must be a number (Hz, the manifest's speed_hz)") from None
    return key, value.strip()


def cmd_calibrate_rig(args):
    import jax.numpy as jnp
    import numpy as np

    from .files.gearbox_file import GearboxFileError, load_gearbox, parse_assignment, read_gearbox_file, set_values
    from .model.simulate import Settings
    from .workflows import rig

    if args.targets:
        _fail("give --targets (a target file) or --manifest (recordings of a rig), not both")
    if args.sensor_filter not in ("auto", "none"):
        _fail(f"--sensor-filter {args.sensor_filter}: a --manifest calibration reads the bearing forces, not the sensor "
              "signal the filter applies to; leave it out")
    try:
        man = rig.load_manifest(args.manifest)
        config = args.config or man.gearbox
        assignments = dict(parse_assignment(a) for a in (args.set or []))
        gb, _ = load_gearbox(config, assignments, allow_implausible=args.allow_implausible)
        names = [n.strip() for n in args.fit.split(",") if n.strip()]
        hold = _holdout(args.holdout) if args.holdout else None
        case = args.case or man.entries[0]["case"]
        cases = sorted({e["case"] for e in man.entries})
        if case not in cases:
            raise ValueError(f"--case {case!r}: the manifest's cases are {cases}")

        def in_fit(e):
            return e["case"] == case and (hold is None or e[{"speed": "speed_hz", "load": "load"}[hold[0]]] != hold[1])

        def held(e):
            return e["case"] == case and hold is not None and not in_fit(e)

        if hold is not None and not any(held(e) for e in man.entries):
            raise ValueError(f"--holdout {args.holdout}: no run of case {case!r} has {hold[0]} = {hold[1]!r}")
        settings = Settings(duration=args.duration or 0.105, settle=0.05 if args.settle is None else args.settle,
                            dt=args.dt or 1e-5, fs=args.fs)
        fit_runs = rig.measure(man, in_fit, progress=not args.no_progress)
        if not fit_runs:
            raise ValueError(f"no run of case {case!r} is left to fit")
        priors = {n: v for n, v in man.priors.items() if n in names}
        problem = rig.RigProblem(gb, fit_runs, man.channels, names, man.loads, priors, settings,
                                 uncertainty_db=man.uncertainty_db, detect_ratio=args.detect_ratio)
        grid = {}
        for a in args.start_grid or []:
            n, _, v = a.partition("=")
            if not v.strip().isdigit():
                raise ValueError(f"--start-grid {a!r}: expected NAME=N (N grid points, an integer >= 2)")
            grid[n.strip()] = int(v)
            rig.grid_values(problem, n.strip(), int(v))
    except (rig.ManifestError, GearboxFileError, ValueError) as e:
        _fail(e)
    t0 = time.perf_counter()
    res = rig.fit_rig(problem, max_iter=args.max_iter, progress=not args.no_progress, start_grid=grid or None)
    if res.grid is not None:
        b = int(np.argmin(res.grid["loss"]))
        print("start grid: " + ", ".join(f"{n} = {v:.4g}" for n, v in zip(res.grid["names"], res.grid["values"][b]))
              + f" of {len(res.grid['loss'])} points has the least loss ({res.grid['loss'][b]:.4g})")
    rep = rig.rig_report(problem, res)
    print(f"calibrated {', '.join(names)}, {len(problem.load_classes)} load torques and "
          f"{len(problem.channels)} transfer paths on {len(problem.amplitude)} lines of {len(fit_runs)} runs "
          f"({case}) in {time.perf_counter() - t0:.1f} s")
    print(res.message)
    if np.isfinite(res.residual_sd_db) and res.residual_sd_db > problem.uncertainty_db:
        print(f"standard errors for the fit's residual sd {res.residual_sd_db:.2f} dB (determined and prior-held are "
              f"judged at the line uncertainty {problem.uncertainty_db:g} dB)")
    print(f"{'parameter':<34} {'value':>12} {'std error':>12}  determined  prior-held")
    for n, v in rep["parameters"].items():
        print(f"{n:<34} {v['value']:12.5g} {v['std_error']:12.3g}  {'yes' if v['determined'] else 'NO':<10}  "
              f"{'yes' if v['prior_held'] else 'no':<5} {v['unit']}")
    if hold is not None:
        held_runs = rig.measure(man, held, progress=not args.no_progress)
        h = rig.holdout_report(problem, res, held_runs)
        rep["holdout"] = h | {"held_out": f"{hold[0]}={hold[1]}"}
        print(f"held out {hold[0]} = {hold[1]}: RMS prediction error {h['rms_db']:.2f} dB over {h['n_lines']} "
              f"detected lines; the naive predictor (nearest fitted {'speed' if hold[0] == 'speed' else 'run'}'s "
              f"measured amplitude) {h['naive_rms_db']:.2f} dB")
        sd = np.array([ln["sd_db"] for ln in h["lines"] if ln["detected"]])
        if sd.size and np.all(np.isfinite(sd)):
            print(f"prediction sd {sd.min():.2f}-{sd.max():.2f} dB (the fit's residual sd {h['fit_residual_sd_db']:.2f} "
                  f"dB with the parameters' uncertainty); {100 * h['within_2sd']:.0f} % of the detected held-out lines "
                  "lie within 2 sd")
    if args.json:
        with open(args.json, "w") as f:
            f.write(_dumps(rep, indent=1))
    if args.out_config:
        from pathlib import Path

        import tomli_w

        try:
            data = set_values(read_gearbox_file(config), assignments | {n: res.values[n] for n in names})
        except GearboxFileError as e:
            _fail(e)
        loads = ", ".join(f"{c} {v:.4g} N m" for c, v in zip(problem.load_classes,
                                                              np.asarray(problem.load_torques(jnp.asarray(res.theta)))))
        head = (f"# gearjax gearbox file written by `gearjax calibrate --manifest {args.manifest}`: {config} with "
                f"the fitted {', '.join(names)}.\n# Fitted load torques (output shaft): {loads}; the transfer "
                "paths are in the --json report.\n")
        Path(args.out_config).write_text(head + tomli_w.dumps(data))
        print(f"wrote {args.out_config}")


def cmd_calibrate(args):
    from .files.targets import TargetsError, load_targets
    from .model.simulate import Settings
    from .workflows.calibrate import Problem, fit
    from .workflows.plots import plot_calibration

    if args.manifest:
        return cmd_calibrate_rig(args)
    if not args.targets:
        _fail("calibrate needs --targets FILE (line amplitudes) or --manifest FILE (recordings of a rig)")
    for flag, v in (("--holdout", args.holdout), ("--out-config", args.out_config), ("--case", args.case),
                    ("--start-grid", args.start_grid)):
        if v:
            _fail(f"{flag} belongs to --manifest calibration (recordings of a rig); --targets fits one target file")
    gb, _ = _load(args)
    try:
        names = [n.strip() for n in args.fit.split(",") if n.strip()]
        targets = load_targets(args.targets, load_nm=args.load_nm, oil_temp_c=args.oil_temp_c)
        problem = Problem(gb, targets, names, Settings(settle=0.05 if args.settle is None else args.settle,
                                                       duration=args.duration or 0.1, dt=args.dt or 5e-6,
                                                       fs=args.fs, sensor_filter=args.sensor_filter),
                          detect_ratio=args.detect_ratio)
    except (TargetsError, ValueError) as e:
        _fail(e)
    t0 = time.perf_counter()
    res = fit(problem, method=args.method, max_iter=args.max_iter, starts=args.starts, progress=not args.no_progress)
    rep = calibration_report(problem, res)
    rep["seconds"] = time.perf_counter() - t0
    if args.json:
        with open(args.json, "w") as f:
            f.write(_dumps(rep, indent=1))
    if args.plot:
        plot_calibration(args.plot, rep)
    print(f"calibrated {', '.join(res.names)} on {len(targets)} targets ({args.targets}) in {rep['seconds']:.1f} s")
    print(res.message)
    print(f"{'parameter':<32} {'value':>12} {'std error':>12}  determined")
    for n, p in rep["parameters"].items():
        print(f"{n:<32} {p['value']:12.5g} {p['std_error']:12.3g}  {'yes' if p['determined'] else 'NO'}   {p['unit']}")
    print(f"{'rpm':>6} {'stage':>5} {'line':>6} {'measured':>11} {'fitted':>11} {'resid dB':>9}")
    for r in rep["targets"]:
        line = f"{r['harmonic']}x" + ("" if r["sideband"] == 0 else f"{r['sideband']:+d}")
        flag = "  (upper bound)" if r["upper_bound"] else ""
        print(f"{r['speed_rpm']:6.0f} {r['stage']:5d} {line:>6} {r['measured']:11.4g} {r['fitted']:11.4g} "
              f"{r['residual_db']:9.2f}{flag}")


@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int | None, pin: bool):
    """The Dask client of `gearjax sweep`: None (one process, vmap chunks), a client of
    the scheduler at `scheduler` (its workers pinned one per core when `pin`), or a local
    cluster of `workers` single-threaded worker processes, each pinned to its own core
    (`gearjax.pin_workers`). Closes what it started."""
    from .workflows.sweep import SweepError

    if workers is not None and scheduler:
        raise SweepError("--workers starts a local cluster and --scheduler connects to one: give one of them")
    if pin and not scheduler:
        raise SweepError("--pin-workers pins the workers of --scheduler ADDRESS (--workers N pins its own)")
    if workers is not None and (isinstance(workers, bool) or workers < 1):
        raise SweepError(f"--workers {workers} is not allowed: it must be an integer >= 1")
    if workers is None and not scheduler:
        yield None
        return
    try:
        import distributed
    except ImportError as e:
        raise SweepError("--workers and --scheduler need Dask: pip install 'gearjax[distributed]'") from e
    from .workflows.runtime import pin_workers

    with contextlib.ExitStack() as stack:
        if scheduler:
            client = stack.enter_context(distributed.Client(scheduler))
        else:
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None))
            client = stack.enter_context(distributed.Client(cluster))
            client.wait_for_workers(workers)
        if pin or not scheduler:
            pin_workers(client)
        yield client


def cmd_sweep(args):
    from .model.simulate import Settings
    from .workflows.sweep import SweepError, parse_grid, sweep

    gb, op = _load(args)
    try:
        if not args.grid:
            raise SweepError("nothing to sweep: give at least one --grid NAME=RANGE, e.g. --grid wear_ratio_1=0:0.1:11 "
                             "(the names: gearjax parameters)")
        grid = parse_grid(args.grid)
        t0 = time.perf_counter()
        with _dask_client(args.scheduler, args.workers, args.pin_workers) as client:
            settings = Settings(duration=args.duration, settle=args.settle, dt=args.dt, fs=args.fs,
                                sensor_filter=args.sensor_filter)
            ds = sweep(gb, op, grid=grid, settings=settings,
                       chunk=args.chunk, out=args.out, resume=args.resume, overwrite=args.overwrite, client=client,
                       progress=not args.no_progress, gearbox_file=args.config)
    except (SweepError, ValueError, RuntimeError) as e:
        _fail(e)
    except KeyboardInterrupt:
        sys.exit(f"gearjax: interrupted; the finished chunks are kept in {args.out}.parts: rerun with --resume")
    n = int(ds.status.size)
    bad = int((ds.status != 0).sum())
    print(f"gearjax: {n} points in {time.perf_counter() - t0:.1f} s, {bad} failed; saved {args.out}")


def cmd_sweep_plot(args):
    import xarray as xr

    from .workflows.plots import plot_sweep

    try:
        ds = xr.load_dataset(args.file, engine="zarr" if str(args.file).endswith(".zarr") else None)
    except (OSError, ValueError) as e:
        _fail(f"{args.file}: cannot read a sweep ({e})")
    try:
        plot_sweep(args.out, ds, args.x, str(args.file))
    except ValueError as e:
        _fail(e)
    print(f"gearjax: saved {args.out}")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="gearjax", description="Differentiable two-stage helical gearbox vibration model")
    parser.add_argument("--no-compile-cache", action="store_true",
                        help="compile afresh and store nothing (default: compiled programs are kept in the user's "
                        "cache folder, gearjax.workflows.runtime.default_cache_dir, so a second run with the same "
                        "shapes starts fast; the environment variable GEARJAX_COMPILE_CACHE=0 does the same, "
                        "GEARJAX_COMPILE_CACHE=FOLDER moves the cache)")
    sub = parser.add_subparsers(dest="command", required=True)
    gearbox = argparse.ArgumentParser(add_help=False)
    gearbox.add_argument("--config", help="gearbox TOML file (default: the embedded thesis gearbox)")
    gearbox.add_argument("--allow-implausible", action="store_true",
                         help="accept values that are possible but implausible, e.g. a gear mass that implies a "
                         "density far from steel's (the error says which; gearjax.files.gearbox_file.plausibility)")
    gearbox.add_argument("--set", action="append", metavar="NAME=VALUE",
                         help="set a gearbox-file value, as if the file said so (repeatable; names and units: gearjax "
                         "parameters; e.g. --set wear_ratio_1=0.05 --set breakage_severity_2=0.2)")
    errors = argparse.ArgumentParser(add_help=False)
    errors.add_argument("--quality-grade", type=int, metavar="G", dest="quality_grade",
                        help="give every gear runout, pitch, profile and lead deviations drawn within the ISO "
                        "1328-1:2013 tolerances of grade G (1-11; the same as --set quality_grade=G)")
    errors.add_argument("--error-seed", type=int, metavar="S", dest="error_seed",
                        help="random stream of that draw (default 0; the same as --set error_seed=S)")
    def short_parent():  # what each sweep point or fit evaluation simulates; one per command, since
        # argparse shares a parent's actions, and calibrate changes their defaults
        short = argparse.ArgumentParser(add_help=False)
        short.add_argument("--duration", type=_number(0, above=True, unit="s"), default=0.1, help="analysed duration per simulation (s, default 0.1)")
        short.add_argument("--settle", type=_number(0, unit="s"), default=0.05, help="discarded start-up per simulation (s, default 0.05)")
        short.add_argument("--dt", type=_number(0, above=True, unit="s"), default=5e-6, help="integration step (s, default 5e-6)")
        short.add_argument("--fs", type=_number(0, above=True, unit="Hz"),
                           help="sample rate the lines are read at (Hz, default 1/(4 dt)); 1/dt reads them without mesh "
                           "harmonics folded from above fs/2")
        short.add_argument("--sensor-filter", **SENSOR_FILTER_ARG)
        short.add_argument("--no-progress", action="store_true", help="no progress bar")
        return short

    short = short_parent()
    p = sub.add_parser("parameters", help="the parameter registry: every name, unit, bound and file key")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_parameters)
    p = sub.add_parser("geometry", help="gear geometry of each stage", parents=[gearbox])
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_geometry)
    p = sub.add_parser("simulate", help="simulate and print mesh-harmonic and sideband amplitudes",
                       parents=[gearbox, errors])
    p.add_argument("--speed-rpm", type=float, help="input-shaft speed (rpm; default from the file, 1485)")
    p.add_argument("--load-nm", type=float, help="load torque on the output shaft (N m; default from the file, 316)")
    p.add_argument("--oil-temp-c", type=float, help="oil temperature (degC; default from the file, 60)")
    p.add_argument("--friction", choices=("none", "constant", "ehl", "mixed"),
                   help="friction model (default from the file: ehl); constant = the mean EHL coefficient")
    p.add_argument("--duration", type=_number(0, above=True, unit="s"), default=1.0, help="analysed steady-state duration (s, default 1)")
    p.add_argument("--settle", type=_number(0, unit="s"), default=0.3, help="discarded start-up time (s, default 0.3)")
    p.add_argument("--dt", type=_number(0, above=True, unit="s"), default=5e-6, help="integration step (s, default 5e-6)")
    p.add_argument("--sensor-filter", **SENSOR_FILTER_ARG)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("modes", help="natural frequencies, damping ratios and dominant DOFs of the linear model",
                       parents=[gearbox])
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_modes)
    p = sub.add_parser("sweep", help="simulate a grid of parameters (vmapped chunks, resumable, optional Dask)",
                       parents=[gearbox, errors, short],
                       description="Cartesian sweep of the parameters given by --grid NAME=RANGE, RANGE "
                       "START:STOP:NUM (inclusive) or a list a,b,c, NAME any parameter that `gearjax parameters` marks "
                       "for sweeps, in its unit. Results (mesh harmonics, sidebands, RMS, status per point) go to a NetCDF "
                       "(.nc) or Zarr (.zarr) file; finished chunks are kept in OUT.parts until the end, so an "
                       "interrupted sweep continues with --resume.")
    p.add_argument("--grid", action="append", metavar="NAME=RANGE",
                   help="a swept parameter and its values (repeatable), e.g. --grid wear_ratio_1=0:0.1:11")
    p.add_argument("--out", required=True, type=_output, help="output file (.nc or .zarr)")
    p.add_argument("--chunk", type=_number(1, integer=True), help="points per vmapped batch (default: bounded to about 1 GiB)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address (tcp://host:8786)")
    p.add_argument("--pin-workers", action="store_true", help="with --scheduler: give each worker of a host its own "
                   "CPU core (the workers must not have run JAX yet; gearjax.pin_workers)")
    p.add_argument("--workers", type=_number(1, integer=True), metavar="N", help="run on a local Dask cluster of N single-threaded "
                   "worker processes, one CPU core each (needs gearjax[distributed]; benchmarks/README.md has the "
                   "measured speed-up)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep from OUT.parts")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("sweep-plot", help="plot harmonic and sideband amplitudes of a sweep file")
    p.add_argument("file", help="a file written by gearjax sweep")
    p.add_argument("--x", help="swept parameter on the x axis (default: the first)")
    p.add_argument("--out", required=True, type=_output, help="output PNG")
    p.set_defaults(func=cmd_sweep_plot)
    p = sub.add_parser("calibrate", help="fit model parameters to measured line amplitudes",
                       parents=[gearbox, short_parent()],
                       description="Fit parameters of the gearbox (any that `gearjax parameters` marks for fits, "
                       "e.g. mesh_damping_ratio, stiffness_density_n_per_mm_um_1, wear_ratio_1) to target amplitudes "
                       "(a gearjax simulate/spectrum JSON report, {'reports': [...]}, {'targets': [...]} or CSV; see "
                       "gearjax.files.targets) by Levenberg-Marquardt on dB residuals; prints the values, their standard "
                       "errors and the residual of every target.")
    p.add_argument("--targets", help="target file (.json or .csv)")
    p.add_argument("--manifest", help="a rig manifest (TOML: gearbox, recordings, channels, load classes, priors; "
                   "docs/guide/rig-calibration.md): fit every run of one case jointly, with a transfer path per "
                   "channel and a torque per load class. Simulates 0.105 s after 0.05 s at dt 1e-5 unless "
                   "--duration/--settle/--dt say otherwise (one intermediate-shaft revolution at 1800 rpm)")
    p.add_argument("--case", help="with --manifest: the case to fit (default: the first run's)")
    p.add_argument("--holdout", metavar="speed=HZ|load=CLASS", help="with --manifest: leave these runs out of the "
                   "fit and report their predicted lines against the measured ones and against the naive predictor")
    p.add_argument("--out-config", metavar="OUT.toml", type=_output, help="with --manifest: write the gearbox file "
                   "with the fitted values, for gearjax simulate/sweep --config")
    p.add_argument("--start-grid", action="append", metavar="NAME=N", help="with --manifest: start the fit from the "
                   "best of N values of NAME across its range (the gearbox file's [ranges]; for a loss with several "
                   "minima, e.g. an unknown helix angle); repeat for a product grid")
    p.add_argument("--fit", required=True, help="comma-separated parameters, e.g. "
                   "mesh_damping_ratio,stiffness_density_n_per_mm_um_1,stiffness_density_n_per_mm_um_2,wear_ratio_1")
    p.add_argument("--method", choices=("lm", "adam", "lbfgs"), default="lm", help="optimiser (default lm)")
    p.add_argument("--max-iter", type=_number(1, integer=True), default=30, help="iteration budget per start (default 30)")
    p.add_argument("--starts", type=_number(1, integer=True), default=1, help="multi-start: number of starts (default 1)")
    p.add_argument("--detect-ratio", type=_number(1), default=2.0,
                   help="targets under this factor times their floor are upper bounds (default 2)")
    p.add_argument("--load-nm", type=_number(0, unit="N m"), help="output-shaft load (N m) for spectrum reports that lack it")
    p.add_argument("--oil-temp-c", type=_number(), help="oil temperature (degC) for spectrum reports that lack it")
    p.add_argument("--json", metavar="OUT", type=_output, help="write the result as JSON to OUT")
    p.add_argument("--plot", metavar="OUT.png", type=_output, help="plot measured against fitted amplitudes")
    p.add_argument("--cores", type=int, help="run on this many CPU cores (default: all the process may use; "
                   "gearjax.workflows.runtime, and benchmarks/README.md for the measured effect)")
    p.set_defaults(func=cmd_calibrate, duration=None, settle=None, dt=None)
    p = sub.add_parser("spectrum", help="mesh-harmonic and sideband amplitudes of a measured recording",
                       description="Mesh lines of one channel of a recording (text/csv, .zip, .npy, .npz, .mat; "
                       "see gearjax.files.recording), in the layout of `gearjax simulate --json`. With a tachometer the "
                       "signal is resampled to the shaft angle first, so speed drift does not smear the lines.")
    p.add_argument("file", help="recording file (a sidecar FILE.toml may give fs_hz, channels, tach_channel, ppr)")
    p.add_argument("--fs", type=_number(0, above=True, unit="Hz"), help="sample rate (Hz)")
    p.add_argument("--member", help="the file to read inside a .zip that holds several")
    p.add_argument("--variable", help="the array to read in a .npz or .mat file that holds several")
    p.add_argument("--channel", type=_index_or_name, help="signal channel: column index counting from 0, or a name "
                   "(default: the first column that is not the tachometer)")
    p.add_argument("--tach-channel", type=_index_or_name, help="tachometer column (index from 0, or name)")
    p.add_argument("--ppr", type=_number(1, integer=True), help="tachometer pulses per revolution")
    p.add_argument("--shaft-hz", type=_number(0, above=True, unit="Hz"), help="tachometer-shaft speed (Hz) when there is no tachometer")
    p.add_argument("--teeth", type=_number(1, integer=True), nargs="+", required=True,
                   help="teeth of each stage's pinion (1 or 2 values; mesh order = teeth x order ratio)")
    p.add_argument("--order-ratio", type=_ratio, nargs="+",
                   help="speed of each stage's pinion shaft over the tachometer shaft, numbers or fractions "
                   "(default 1 for one stage; PHM09 helical: --teeth 16 24 --order-ratio 1 16/48)")
    p.add_argument("--harmonics", type=_number(1, integer=True), default=3, help="mesh harmonics to report (default 3)")
    p.add_argument("--revs-per-segment", type=_number(1, integer=True), help="with a tachometer: revolutions per averaged segment "
                   "(default: the whole record, finest order resolution)")
    p.add_argument("--segment-s", type=_number(0, above=True, unit="s"), help="without a tachometer: seconds per averaged segment (default: all)")
    p.add_argument("--plot", type=_output, help="save the spectrum with the lines marked to this PNG file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_spectrum)
    args = parser.parse_args(argv)
    if not args.no_compile_cache:
        from .workflows.runtime import use_compilation_cache

        try:
            use_compilation_cache()
        except OSError as e:
            parser.error(str(e))
    if getattr(args, "cores", None) is not None:
        from .workflows.runtime import use_cpu_cores

        try:
            use_cpu_cores(args.cores)
        except (ValueError, RuntimeError) as e:
            parser.error(f"--cores: {e}")
    args.func(args)


def run():
    """The `gearjax` console command: `main` in a process of its own.

    diffrax checks the save times of every run with `eqx.error_if`, a host callback at run
    time, and JAX stores no program holding one in the persistent compilation cache.
    `gearjax simulate` decides every check before it runs (its inputs are concrete; it reads
    failures from `Response.status`), so for its own process it sets equinox's runtime
    checks to return NaN instead of calling back (`EQX_ON_ERROR=nan`, the setting diffrax's
    maintainer gives for caching, patrick-kidger/diffrax#664), unless `EQX_ON_ERROR` is set
    or the cache is off. The other commands keep equinox's checks (a sweep or a fit traces
    its gearboxes, and a traced check must still raise), so their programs that hold one
    are compiled afresh. `main` called from Python leaves equinox as it is.
    """
    import os

    off = os.environ.get("GEARJAX_COMPILE_CACHE", "").strip().lower() in ("0", "off", "false", "no")
    command = next((a for a in sys.argv[1:] if not a.startswith("-")), None)
    if command == "simulate" and "EQX_ON_ERROR" not in os.environ and not off and "--no-compile-cache" not in sys.argv:
        try:
            # equinox reads this module variable when a check is traced (EQX_ON_ERROR only at import)
            import equinox._errors as eqx_errors

            eqx_errors.EQX_ON_ERROR = "nan"
        except (ImportError, AttributeError):  # pragma: no cover - equinox moved it: runs stay correct, uncached
            pass
    main()


if __name__ == "__main__":
    run()
