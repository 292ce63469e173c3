"""Command line: `gearjax geometry`, `gearjax simulate`, `gearjax spectrum`, `gearjax modes`."""

from __future__ import annotations

import argparse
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
    args.func(args)


if __name__ == "__main__":
    main()
