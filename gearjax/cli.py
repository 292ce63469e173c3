"""Command line: `gearjax geometry`, `simulate`, `spectrum`, `modes`, `calibrate`."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time

import numpy as np


def _load(args):
    from .io import GearboxFileError, load_gearbox

    try:
        return load_gearbox(args.config)
    except GearboxFileError as e:
        sys.exit(f"gearjax: error: {e}")


def geometry_report(gearbox) -> dict:
    """Per-stage geometry in human units (mm, deg), the `gearjax geometry --json` layout."""
    out = []
    for s in gearbox.stages:
        g = s.geometry()
        out.append({
            "alpha_t_deg": math.degrees(float(g.alpha_t)), "alpha_wt_deg": math.degrees(float(g.alpha_wt)),
            "beta_b_deg": math.degrees(float(g.beta_b)),
            "base_radius_mm": [float(g.r_bp) * 1e3, float(g.r_bg) * 1e3],
            "tip_radius_mm": [float(g.r_ap) * 1e3, float(g.r_ag) * 1e3],
            "root_radius_mm": [float(g.r_fp) * 1e3, float(g.r_fg) * 1e3],
            "centre_distance_mm": float(g.a_w) * 1e3, "base_pitch_mm": float(g.p_bt) * 1e3,
            "L_AB_mm": float(g.L_AB) * 1e3, "L_AC_mm": float(g.L_AC) * 1e3, "L_CP_mm": float(g.L_CP) * 1e3,
            "L_PD_mm": float(g.L_PD) * 1e3, "L_CD_mm": float(g.L_CD) * 1e3,
            "eps_alpha": float(g.eps_a), "eps_beta": float(g.eps_b), "eps_gamma": float(g.eps_g),
            "pairs": s.n_pairs,
        })
    return {"stages": out}


def lines_report(lines, mesh_frequency_hz, shaft_frequency_hz, operating_point: dict, units: str,
                 with_floor: bool = True, sideband_shaft_hz=None) -> dict:
    """The JSON layout shared by `gearjax simulate` and `gearjax spectrum`: harmonic and
    first-order sideband amplitudes of each stage, and the noise floor next to each line
    (`gearjax.spectrum.MeshLines`, one sideband order; null when `with_floor` is False)."""
    harm, side = np.asarray(lines.harmonics), np.asarray(lines.sidebands)
    hf, sf = np.asarray(lines.harmonic_floor), np.asarray(lines.sideband_floor)
    S, n_h = harm.shape

    def per_stage(h, s):
        return ({f"stage{j + 1}": {str(i + 1): float(h[j, i]) for i in range(n_h)} for j in range(S)},
                {f"stage{j + 1}": {str(i + 1): {"lower": float(s[j, i, 0, 0]), "upper": float(s[j, i, 0, 1])}
                                   for i in range(n_h)} for j in range(S)})

    h, sb = per_stage(harm, side)
    h_f, sb_f = per_stage(hf, sf) if with_floor else (None, None)
    return {
        "operating_point": operating_point,
        "mesh_frequency_hz": [float(f) for f in np.asarray(mesh_frequency_hz)],
        "shaft_frequency_hz": [float(f) for f in np.asarray(shaft_frequency_hz)],
        "sideband_shaft_hz": [float(f) for f in np.asarray(
            shaft_frequency_hz if sideband_shaft_hz is None else sideband_shaft_hz)][:S],
        "harmonics": h,
        "sidebands": sb,
        "noise_floor": {"harmonics": h_f, "sidebands": sb_f},
        "units": units,
    }


def mesh_report(response, op_human: dict, sideband_shafts=(0, 1)) -> dict:
    """Mesh-harmonic and sideband amplitudes in the `gearjax simulate --json` layout;
    sidebands at the shafts `sideband_shafts` (see `spectrum.mesh_lines`)."""
    from .spectrum import mesh_lines

    kw = dict(harmonics=(1, 2, 3), sidebands=(1,), sideband_shafts=sideband_shafts)
    try:
        lines, with_floor = mesh_lines(response, floor=True, **kw), True
    except ValueError as e:  # a record too short to resolve the bins beside a line
        print(f"gearjax: no noise floor: {e}", file=sys.stderr)
        lines, with_floor = mesh_lines(response, floor=False, **kw), False
    fr = np.asarray(response.shaft_frequency)[list(sideband_shafts)]
    return lines_report(lines, response.mesh_frequency, response.shaft_frequency, op_human, "m/s^2", with_floor, fr)


def print_lines(rep: dict, what: str):
    for j, key in enumerate(rep["harmonics"]):
        fm = rep["mesh_frequency_hz"][j]
        print(f"stage {j + 1}: f_m = {fm:.2f} Hz, sidebands at +- {rep['sideband_shaft_hz'][j]:.3f} Hz   amplitudes of "
              f"{what} ({rep['units']}), noise floor in brackets")
        for i, a in rep["harmonics"][key].items():
            sb = rep["sidebands"][key][i]
            nf = rep["noise_floor"]

            def fmt(key2, side=None, key=key, i=i, nf=nf):
                if nf[key2] is None:
                    return "      n/a"
                v = nf[key2][key][i]
                return f"{(v if side is None else v[side]):9.3g}"

            print(f"  {i}x f_m: {a:10.4g} [{fmt('harmonics')}]   lower sideband {sb['lower']:10.4g} "
                  f"[{fmt('sidebands', 'lower')}]   upper sideband {sb['upper']:10.4g} [{fmt('sidebands', 'upper')}]")


def cmd_geometry(args):
    gb, _ = _load(args)
    rep = geometry_report(gb)
    if args.json:
        print(json.dumps(rep, indent=2))
        return
    for j, st in enumerate(rep["stages"]):
        print(f"stage {j + 1}:")
        for k, v in st.items():
            print(f"  {k:20s} {v if not isinstance(v, float) else f'{v:.4f}'}")


def cmd_simulate(args):
    import equinox as eqx

    from .dynamics import friction_model
    from .faults import parse_breakage, sideband_shafts, with_breakage, with_wear
    from .gearbox import OperatingPoint
    from .simulate import SimulationError, simulate

    gb, op = _load(args)
    speed = args.speed_rpm if args.speed_rpm is not None else float(op.speed) * 60 / (2 * math.pi)
    load = args.load_nm if args.load_nm is not None else float(op.load_torque)
    temp = args.oil_temp_c if args.oil_temp_c is not None else float(op.oil_temperature) - 273.15
    try:
        op = OperatingPoint.from_human(speed, load, temp)
        if args.wear_ratio is not None:
            gb = with_wear(gb, args.wear_ratio, args.wear_stage, args.wear_gear)
        if args.breakage is not None:
            br, stage = parse_breakage(args.breakage)
            gb = with_breakage(gb, br, stage)
        if args.friction is not None:
            gb = eqx.tree_at(lambda g: g.friction, gb, friction_model(args.friction, gb, op))
            if args.friction == "constant":
                print(f"gearjax: constant friction mu = {float(gb.friction.mu):.4f} (mean of EHL)", file=sys.stderr)
    except ValueError as e:
        sys.exit(f"gearjax: error: {e}")
    t0 = time.time()
    print(f"gearjax: simulating {args.settle + args.duration:g} s (settle {args.settle:g} s) at dt = {args.dt:g} s ...",
          file=sys.stderr)
    try:
        resp = simulate(gb, op, duration=args.duration, settle=args.settle, dt=args.dt, progress=not args.no_progress)
    except (SimulationError, ValueError) as e:
        sys.exit(f"gearjax: error: {e}")
    shafts = sideband_shafts(br.gear, stage) if args.breakage is not None else sideband_shafts()
    rep = mesh_report(resp, {"speed_rpm": speed, "load_nm": load, "oil_temp_c": temp}, shafts)
    print(f"gearjax: done in {time.time() - t0:.1f} s", file=sys.stderr)
    if args.json:
        print(json.dumps(rep, indent=2))
        return
    print(f"operating point: {speed:g} rpm, {load:g} N m (output shaft), oil {temp:g} degC; "
          f"shaft frequencies {', '.join(f'{f:.3f}' for f in rep['shaft_frequency_hz'])} Hz")
    print_lines(rep, "the sensor signal")


def cmd_modes(args):
    from .modal import modes_report

    gb, op = _load(args)
    rep = modes_report(gb, op)
    if args.json:
        print(json.dumps(rep, indent=2))
        return
    print("linear model at the mean mesh stiffness, no friction (thesis 5.10.1)")
    print(f"{'mode':>4} {'f (Hz)':>10} {'damping':>8}  dominant DOFs (kinetic-energy fraction)")
    for k, m in enumerate(rep["modes"]):
        dofs = ", ".join(f"{d['dof']} {d['energy_fraction']:.2f}" for d in m["dominant_dofs"])
        print(f"{k + 1:4d} {m['frequency_hz']:10.2f} {m['damping_ratio']:8.3f}  {dofs}")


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
    return int(text) if text.lstrip("-").isdigit() else text


def spectrum_analysis(rec, channel, teeth, order_ratio, harmonics: int = 3, shaft_hz=None, revs_per_segment=None,
                      segment_s=None):
    """Mesh lines of one channel of a `Recording`: in the angle domain when it has a
    tachometer (speed drift does not smear the lines), else in the time domain at
    `shaft_hz`. **Returns:** `(MeshLines, mesh_hz, shaft_hz (per stage pinion shaft),
    (f, amplitude) spectrum for plotting, domain)`."""
    from .spectrum import mesh_line_amplitudes, welch_spectrum
    from .synchronous import order_lines, order_spectrum

    teeth = np.asarray(teeth, dtype=float)
    ratio = np.asarray(order_ratio, dtype=float)
    x = rec.channel(channel)
    hs = tuple(range(1, harmonics + 1))
    if rec.tach is not None:
        f0 = rec.shaft_speed()
        angle, a, b = rec.shaft_angle()
        lines = order_lines(x[a:b], angle, teeth * ratio, ratio, hs, (1,), revs_per_segment=revs_per_segment)
        o, amp = order_spectrum(x[a:b], angle, revs_per_segment=revs_per_segment)
        f_plot = np.asarray(o) * f0
        lines = lines._replace(harmonic_frequency=lines.harmonic_frequency * f0,
                               sideband_frequency=lines.sideband_frequency * f0)
        domain = "angle"
    else:
        if shaft_hz is None:
            raise ValueError(f"{rec.source}: no tachometer channel, so the shaft speed is unknown: "
                             "give --tach-channel and --ppr, or --shaft-hz")
        f0 = float(shaft_hz)
        nper = None if segment_s is None else int(round(segment_s * rec.fs))
        lines = mesh_line_amplitudes(x, rec.fs, teeth * ratio * f0, ratio * f0, hs, (1,), nperseg=nper)
        f_plot, amp = welch_spectrum(x, rec.fs, nperseg=nper)
        domain = "time"
    return lines, teeth * ratio * f0, ratio * f0, (np.asarray(f_plot), np.asarray(amp)), domain


def plot_lines(path, spectrum, rep: dict, title: str):
    """Save the amplitude spectrum with the mesh harmonics and sidebands marked."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ValueError("--plot needs matplotlib: pip install 'gearjax[plot]'") from None
    f, amp = spectrum
    n_h = len(next(iter(rep["harmonics"].values())))
    fmax = (n_h + 0.5) * max(rep["mesh_frequency_hz"])
    keep = (f > 0) & (f <= fmax)
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    ax.semilogy(f[keep], amp[keep], lw=0.6, color="0.35", label="amplitude spectrum")
    colours = ("tab:red", "tab:blue")
    for j, key in enumerate(rep["harmonics"]):
        fm, fr = rep["mesh_frequency_hz"][j], rep["shaft_frequency_hz"][j]
        for i, a in rep["harmonics"][key].items():
            fi = int(i) * fm
            ax.plot(fi, a, "v", color=colours[j % 2], ms=7, label=f"stage {j + 1}: i f_m" if i == "1" else None)
            sb = rep["sidebands"][key][i]
            ax.plot([fi - fr, fi + fr], [sb["lower"], sb["upper"]], "o", mfc="none", color=colours[j % 2], ms=5,
                    label=f"stage {j + 1}: i f_m +- f_r" if i == "1" else None)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"amplitude ({rep['units']})")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def cmd_spectrum(args):
    from pathlib import Path

    from .recording import RecordingError, load_recording

    try:
        if len(args.order_ratio or [1.0]) != len(args.teeth):
            raise ValueError(f"--order-ratio needs one value per --teeth value ({len(args.teeth)}): the speed of each "
                             f"stage's pinion shaft over the tachometer shaft, e.g. --teeth 16 24 --order-ratio 1 16/48")
        if (args.tach_channel is None) != (args.ppr is None):
            raise ValueError("--tach-channel and --ppr go together")
        if args.harmonics < 1:
            raise ValueError(f"--harmonics = {args.harmonics} must be >= 1")
        rec = load_recording(args.file, fs=args.fs, tach_channel=args.tach_channel, ppr=args.ppr,
                             channels=None if args.channel is None else [args.channel])
        lines, fm, fr, spec, domain = spectrum_analysis(
            rec, 0, args.teeth, args.order_ratio or [1.0], args.harmonics, args.shaft_hz, args.revs_per_segment,
            args.segment_s)
    except (RecordingError, ValueError) as e:
        sys.exit(f"gearjax: error: {e}")
    op = {"shaft_speed_rpm": float(fr[0] / (args.order_ratio or [1.0])[0] * 60), "channel": rec.names[0],
          "source": str(Path(args.file).name), "analysis": domain}
    rep = lines_report(lines, fm, fr, op, rec.units[0])
    if args.plot:
        try:
            plot_lines(args.plot, spec, rep, f"{Path(args.file).name}, channel {rec.names[0]}, "
                       f"{op['shaft_speed_rpm']:.1f} rpm ({domain}-domain analysis)")
        except ValueError as e:
            sys.exit(f"gearjax: error: {e}")
        print(f"gearjax: saved {args.plot}", file=sys.stderr)
    if args.json:
        print(json.dumps(rep, indent=2))
        return
    print(f"{rep['operating_point']['source']}, channel {rec.names[0]}: tachometer shaft {op['shaft_speed_rpm']:.2f} rpm "
          f"({domain}-domain analysis)")
    print_lines(rep, f"channel {rec.names[0]}")


def calibration_report(problem, res) -> dict:
    """The `gearjax calibrate --json` layout: fitted values, standard errors, whether each is
    determined, the correlation matrix and one row per target (measured, fitted, residual)."""
    from .calibrate import PARAMETERS

    t = problem.targets
    a = res.amplitudes
    rows = []
    for k in range(len(t)):
        sp, ld, tc = (float(x) for x in t.operating_points[t.op_index[k]])
        rows.append({"speed_rpm": sp, "load_nm": ld, "oil_temp_c": tc, "stage": int(t.stage[k]),
                     "harmonic": int(t.harmonic[k]), "sideband": int(t.sideband[k]),
                     "measured": float(t.amplitude[k]), "fitted": float(a[k]),
                     "residual_db": float(res.residuals_db[k]), "upper_bound": bool(res.upper[k])})
    return {
        "parameters": {n: {"value": res.values[n], "std_error": res.std_errors[n], "determined": res.determined[n],
                           "description": PARAMETERS[n][0], "unit": PARAMETERS[n][1]} for n in res.names},
        "correlation": np.asarray(res.correlation).tolist(),
        "loss": res.loss, "iterations": res.iterations, "history": res.history, "starts": res.starts,
        "identifiable": res.identifiable, "message": res.message, "targets": rows,
    }


def plot_calibration(path, rep: dict):
    """Measured against fitted amplitude of every target, one panel per operating point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ops = sorted({(r["speed_rpm"], r["load_nm"], r["oil_temp_c"]) for r in rep["targets"]})
    fig, axes = plt.subplots(len(ops), 1, figsize=(9, 2.8 * len(ops)), squeeze=False)
    for ax, op in zip(axes[:, 0], ops):
        rows = [r for r in rep["targets"] if (r["speed_rpm"], r["load_nm"], r["oil_temp_c"]) == op]
        x = np.arange(len(rows))
        lab = [f"{r['stage']}:{r['harmonic']}x" + ("" if r["sideband"] == 0 else f"{r['sideband']:+d}") for r in rows]
        m = np.array([r["measured"] for r in rows])
        f = np.array([r["fitted"] for r in rows])
        up = np.array([r["upper_bound"] for r in rows])
        ax.semilogy(x[~up], m[~up], "ko", label="measured")
        if up.any():
            ax.semilogy(x[up], m[up], "kv", mfc="none", label="measured, below floor (upper bound)")
        ax.semilogy(x, f, "r_", ms=14, mew=2, label="fitted model")
        ax.set_xticks(x, lab, rotation=90, fontsize=7)
        ax.set_ylabel("amplitude")
        ax.set_title(f"{op[0]:.0f} rpm, {op[1]:.0f} N m, {op[2]:.0f} degC", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("stage : harmonic, sideband order")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def cmd_calibrate(args):
    from .calibrate import Problem, Settings, expand, fit
    from .targets import TargetsError, load_targets

    gb, _ = _load(args)
    try:
        names = expand(args.fit)
        targets = load_targets(args.targets, load_nm=args.load_nm, oil_temp_c=args.oil_temp_c)
        problem = Problem(gb, targets, names, Settings(settle=args.settle, duration=args.duration, dt=args.dt),
                          detect_ratio=args.detect_ratio)
    except (TargetsError, ValueError) as e:
        sys.exit(f"gearjax: error: {e}")
    t0 = time.perf_counter()
    res = fit(problem, method=args.method, max_iter=args.max_iter, starts=args.starts, progress=not args.no_progress)
    rep = calibration_report(problem, res)
    rep["seconds"] = time.perf_counter() - t0
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rep, f, indent=1)
    if args.plot:
        plot_calibration(args.plot, rep)
    print(f"calibrated {', '.join(res.names)} on {len(targets)} targets ({args.targets}) in {rep['seconds']:.1f} s")
    print(res.message)
    print(f"{'parameter':<18} {'value':>12} {'std error':>12}  determined")
    for n, p in rep["parameters"].items():
        print(f"{n:<18} {p['value']:12.5g} {p['std_error']:12.3g}  {'yes' if p['determined'] else 'NO'}   {p['unit']}")
    print(f"{'rpm':>6} {'stage':>5} {'line':>6} {'measured':>11} {'fitted':>11} {'resid dB':>9}")
    for r in rep["targets"]:
        line = f"{r['harmonic']}x" + ("" if r["sideband"] == 0 else f"{r['sideband']:+d}")
        flag = "  (upper bound)" if r["upper_bound"] else ""
        print(f"{r['speed_rpm']:6.0f} {r['stage']:5d} {line:>6} {r['measured']:11.4g} {r['fitted']:11.4g} "
              f"{r['residual_db']:9.2f}{flag}")


SWEEP_FLAGS = ("wear_ratio", "wear_ratio_2", "breakage", "breakage_2", "speed_rpm", "load_nm", "oil_temp_c", "damping",
               "stiffness_1", "stiffness_2", "bearing_stiffness")


@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int | None, pin: bool):
    """The Dask client of `gearjax sweep`: None (one process, vmap chunks), a client of
    the scheduler at `scheduler` (its workers pinned one per core when `pin`), or a local
    cluster of `workers` single-threaded worker processes, each pinned to its own core
    (`gearjax.pin_workers`). Closes what it started."""
    from .sweep import SweepError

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
    from .sweep import pin_workers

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
    from .sweep import Settings, SweepError, parse_range, sweep

    gb, op = _load(args)
    try:
        grid = {n: parse_range(getattr(args, n), "--" + n.replace("_", "-")) for n in SWEEP_FLAGS
                if getattr(args, n) is not None}
        if not grid:
            raise SweepError("nothing to sweep: give at least one of " + ", ".join("--" + n.replace("_", "-")
                                                                                   for n in SWEEP_FLAGS))
        t0 = time.perf_counter()
        with _dask_client(args.scheduler, args.workers, args.pin_workers) as client:
            ds = sweep(gb, op, grid=grid, settings=Settings(duration=args.duration, settle=args.settle, dt=args.dt),
                       chunk=args.chunk, out=args.out, resume=args.resume, overwrite=args.overwrite, client=client,
                       progress=not args.no_progress, gearbox_file=args.config)
    except (SweepError, ValueError, RuntimeError) as e:
        sys.exit(f"gearjax: error: {e}")
    except KeyboardInterrupt:
        sys.exit(f"gearjax: interrupted; the finished chunks are kept in {args.out}.parts: rerun with --resume")
    n = int(ds.status.size)
    bad = int((ds.status != 0).sum())
    print(f"gearjax: {n} points in {time.perf_counter() - t0:.1f} s, {bad} failed; saved {args.out}")


def cmd_sweep_plot(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import xarray as xr

    try:
        ds = xr.load_dataset(args.file, engine="zarr" if str(args.file).endswith(".zarr") else None)
    except (OSError, ValueError) as e:
        sys.exit(f"gearjax: error: {args.file}: cannot read a sweep ({e})")
    swept = ds.attrs.get("swept", "").split()
    if not swept or "point" in ds.dims:
        sys.exit(f"gearjax: error: {args.file}: sweep-plot draws grid sweeps (parameters as dimensions)")
    x = args.x or swept[0]
    if x not in swept:
        sys.exit(f"gearjax: error: --x {x!r} is not a swept parameter of {args.file} ({swept})")
    others = [n for n in swept if n != x]
    h = ds.harmonic_amplitude.stack(curve=others) if others else ds.harmonic_amplitude.expand_dims(curve=[0])
    sb = ds.sideband_amplitude.isel(order=0).mean("side")
    sb = sb.stack(curve=others) if others else sb.expand_dims(curve=[0])
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    xs = ds[x].values
    unit = ds[x].attrs.get("units", "")
    for j, stage in enumerate(ds.stage.values):
        for c in range(h.sizes["curve"]):
            lab = "" if not others else ", ".join(f"{n}={v:g}" for n, v in zip(others, np.atleast_1d(h.curve.values[c])))
            for i, hh in enumerate(ds.harmonic.values):
                axes[0, j].plot(xs, h.sel(stage=stage, harmonic=hh).isel(curve=c), marker="o", ms=3,
                                label=f"{hh}x f_m{stage}" + (f" ({lab})" if lab else ""))
                axes[1, j].plot(xs, sb.sel(stage=stage, harmonic=hh).isel(curve=c), marker="o", ms=3,
                                label=f"{hh}x f_m{stage} +- f_r" + (f" ({lab})" if lab else ""))
        axes[0, j].set_title(f"stage {stage}: mesh harmonics")
        axes[1, j].set_title(f"stage {stage}: first sidebands (mean of lower and upper)")
        axes[1, j].set_xlabel(f"{x} ({unit})")
        for ax in axes[:, j]:
            ax.set_ylabel("amplitude (m/s^2)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6)
    fig.suptitle(f"{args.file}: line amplitudes against {x}")
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"gearjax: saved {args.out}")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="gearjax", description="Differentiable two-stage helical gearbox vibration model")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("geometry", help="gear geometry of each stage")
    p.add_argument("--config", help="gearbox TOML file (default: the embedded thesis gearbox)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_geometry)
    p = sub.add_parser("simulate", help="simulate and print mesh-harmonic and sideband amplitudes")
    p.add_argument("--config", help="gearbox TOML file (default: the embedded thesis gearbox)")
    p.add_argument("--speed-rpm", type=float, help="input-shaft speed (rpm; default from the file, 1485)")
    p.add_argument("--load-nm", type=float, help="load torque on the output shaft (N m; default from the file, 316)")
    p.add_argument("--oil-temp-c", type=float, help="oil temperature (degC; default from the file, 60)")
    p.add_argument("--wear-ratio", type=float, help="uniform wear depth as a fraction of L_CD (thesis: 0-0.10)")
    p.add_argument("--wear-stage", type=int, choices=(1, 2), default=1, help="worn stage (default 1)")
    p.add_argument("--wear-gear", choices=("pinion", "gear"), default="pinion",
                   help="worn gear of that stage (default pinion: removes the start of the path of contact)")
    p.add_argument("--breakage", metavar="MODE:SEVERITY[:GEAR[:TOOTH]]",
                   help="one broken tooth: MODE rectangular|triangular|slice, SEVERITY fraction in [0, 1) "
                   "(thesis 0.2, 0.4), GEAR p1|g1|p2|g2 (default p1), TOOTH index (default 0)")
    p.add_argument("--friction", choices=("none", "constant", "ehl"),
                   help="friction model (default from the file: ehl); constant = the mean EHL coefficient")
    p.add_argument("--duration", type=float, default=1.0, help="analysed steady-state duration (s, default 1)")
    p.add_argument("--settle", type=float, default=0.3, help="discarded start-up time (s, default 0.3)")
    p.add_argument("--dt", type=float, default=5e-6, help="integration step (s, default 5e-6)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("modes", help="natural frequencies, damping ratios and dominant DOFs of the linear model")
    p.add_argument("--config", help="gearbox TOML file (default: the embedded thesis gearbox)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_modes)
    p = sub.add_parser("sweep", help="simulate a grid of parameters (vmapped chunks, resumable, optional Dask)",
                       description="Cartesian sweep of the given parameters; each takes START:STOP:NUM (inclusive) "
                       "or a list a,b,c. Results (mesh harmonics, sidebands, RMS, status per point) go to a NetCDF "
                       "(.nc) or Zarr (.zarr) file; finished chunks are kept in OUT.parts until the end, so an "
                       "interrupted sweep continues with --resume.")
    p.add_argument("--config", help="gearbox TOML file (default: the embedded thesis gearbox)")
    from .sweep import PARAMETERS as _SP

    for n in SWEEP_FLAGS:
        p.add_argument("--" + n.replace("_", "-"), metavar="RANGE", help=f"{_SP[n][0]} ({_SP[n][1]})")
    p.add_argument("--out", required=True, help="output file (.nc or .zarr)")
    p.add_argument("--chunk", type=int, help="points per vmapped batch (default: bounded to about 1 GiB)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address (tcp://host:8786)")
    p.add_argument("--pin-workers", action="store_true", help="with --scheduler: give each worker of a host its own "
                   "CPU core (the workers must not have run JAX yet; gearjax.pin_workers)")
    p.add_argument("--workers", type=int, metavar="N", help="run on a local Dask cluster of N single-threaded "
                   "worker processes, one CPU core each (needs gearjax[distributed]). On the 2-core development "
                   "machine 2 workers ran a 64-point sweep 1.66x faster than one process (benchmarks/README.md)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep from OUT.parts")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    p.add_argument("--duration", type=float, default=0.1, help="analysed duration per point (s, default 0.1)")
    p.add_argument("--settle", type=float, default=0.05, help="discarded start-up per point (s, default 0.05)")
    p.add_argument("--dt", type=float, default=5e-6, help="integration step (s, default 5e-6)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
    p = sub.add_parser("sweep-plot", help="plot harmonic and sideband amplitudes of a sweep file")
    p.add_argument("file", help="a file written by gearjax sweep")
    p.add_argument("--x", help="swept parameter on the x axis (default: the first)")
    p.add_argument("--out", required=True, help="output PNG")
    p.set_defaults(func=cmd_sweep_plot)
    p = sub.add_parser("calibrate", help="fit model parameters to measured line amplitudes",
                       description="Fit named parameters (damping, stiffness, stiffness_1, stiffness_2, wear, wear_1, "
                       "wear_2, breakage, breakage_1, breakage_2, bearing, gain) of the gearbox to target amplitudes "
                       "(a gearjax simulate/spectrum JSON report, {'reports': [...]}, {'targets': [...]} or CSV; see "
                       "gearjax.targets) by Levenberg-Marquardt on dB residuals; prints the values, their standard "
                       "errors and the residual of every target.")
    p.add_argument("--config", help="gearbox TOML file: the start and everything held fixed (default: thesis gearbox)")
    p.add_argument("--targets", required=True, help="target file (.json or .csv)")
    p.add_argument("--fit", required=True, help="comma-separated parameters, e.g. damping,stiffness,wear")
    p.add_argument("--method", choices=("lm", "adam", "lbfgs"), default="lm", help="optimiser (default lm)")
    p.add_argument("--max-iter", type=int, default=30, help="iteration budget per start (default 30)")
    p.add_argument("--starts", type=int, default=1, help="multi-start: number of starts (default 1)")
    p.add_argument("--detect-ratio", type=float, default=2.0,
                   help="targets under this factor times their floor are upper bounds (default 2)")
    p.add_argument("--load-nm", type=float, help="output-shaft load (N m) for spectrum reports that lack it")
    p.add_argument("--oil-temp-c", type=float, help="oil temperature (degC) for spectrum reports that lack it")
    p.add_argument("--duration", type=float, default=0.1, help="analysed duration per evaluation (s, default 0.1)")
    p.add_argument("--settle", type=float, default=0.05, help="discarded start-up per evaluation (s, default 0.05)")
    p.add_argument("--dt", type=float, default=5e-6, help="integration step (s, default 5e-6)")
    p.add_argument("--json", metavar="OUT", help="write the result as JSON to OUT")
    p.add_argument("--plot", metavar="OUT.png", help="plot measured against fitted amplitudes")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--cores", type=int, help="run on this many CPU cores (default: all the process may use). On "
                   "the 2-core development machine one core made the fit's iterations 1.16x faster (25.5 against "
                   "29.7 s) and its compilation 1.7x slower (26.0 against 15.2 s) (gearjax.runtime)")
    p.set_defaults(func=cmd_calibrate)
    p = sub.add_parser("spectrum", help="mesh-harmonic and sideband amplitudes of a measured recording",
                       description="Mesh lines of one channel of a recording (text/csv, .zip, .npy, .npz, .mat; "
                       "see gearjax.recording), in the layout of `gearjax simulate --json`. With a tachometer the "
                       "signal is resampled to the shaft angle first, so speed drift does not smear the lines.")
    p.add_argument("file", help="recording file (a sidecar FILE.toml may give fs_hz, channels, tach_channel, ppr)")
    p.add_argument("--fs", type=float, help="sample rate (Hz)")
    p.add_argument("--channel", type=_index_or_name, help="signal channel: column index counting from 0, or a name "
                   "(default: the first column that is not the tachometer)")
    p.add_argument("--tach-channel", type=_index_or_name, help="tachometer column (index from 0, or name)")
    p.add_argument("--ppr", type=int, help="tachometer pulses per revolution")
    p.add_argument("--shaft-hz", type=float, help="tachometer-shaft speed (Hz) when there is no tachometer")
    p.add_argument("--teeth", type=int, nargs="+", required=True,
                   help="teeth of each stage's pinion (1 or 2 values; mesh order = teeth x order ratio)")
    p.add_argument("--order-ratio", type=_ratio, nargs="+",
                   help="speed of each stage's pinion shaft over the tachometer shaft, numbers or fractions "
                   "(default 1 for one stage; PHM09 helical: --teeth 16 24 --order-ratio 1 16/48)")
    p.add_argument("--harmonics", type=int, default=3, help="mesh harmonics to report (default 3)")
    p.add_argument("--revs-per-segment", type=int, help="with a tachometer: revolutions per averaged segment "
                   "(default: the whole record, finest order resolution)")
    p.add_argument("--segment-s", type=float, help="without a tachometer: seconds per averaged segment (default: all)")
    p.add_argument("--plot", help="save the spectrum with the lines marked to this PNG file")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_spectrum)
    args = parser.parse_args(argv)
    if getattr(args, "cores", None) is not None:
        from .runtime import use_cpu_cores

        try:
            use_cpu_cores(args.cores)
        except (ValueError, RuntimeError) as e:
            parser.error(f"--cores: {e}")
    args.func(args)


if __name__ == "__main__":
    main()
