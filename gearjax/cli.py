"""Command line: `gearjax geometry`, `gearjax simulate`."""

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


def mesh_report(response, op_human: dict) -> dict:
    """Mesh-harmonic and sideband amplitudes in the `gearjax simulate --json` layout."""
    from .spectrum import mesh_lines

    harm, side = mesh_lines(response, harmonics=(1, 2, 3), sidebands=(1,))
    harm, side = np.asarray(harm), np.asarray(side)
    return {
        "operating_point": op_human,
        "mesh_frequency_hz": [float(f) for f in np.asarray(response.mesh_frequency)],
        "shaft_frequency_hz": [float(f) for f in np.asarray(response.shaft_frequency)],
        "harmonics": {f"stage{j + 1}": {str(i + 1): float(harm[j, i]) for i in range(3)} for j in range(2)},
        "sidebands": {f"stage{j + 1}": {str(i + 1): {"lower": float(side[j, i, 0, 0]), "upper": float(side[j, i, 0, 1])}
                                        for i in range(3)} for j in range(2)},
        "units": "m/s^2",
    }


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

    from .gearbox import OperatingPoint
    from .io import make_friction
    from .simulate import SimulationError, simulate

    gb, op = _load(args)
    speed = args.speed_rpm if args.speed_rpm is not None else float(op.speed) * 60 / (2 * math.pi)
    load = args.load_nm if args.load_nm is not None else float(op.load_torque)
    temp = args.oil_temp_c if args.oil_temp_c is not None else float(op.oil_temperature) - 273.15
    try:
        op = OperatingPoint.from_human(speed, load, temp)
        if args.wear_ratio is not None:
            if not 0.0 <= args.wear_ratio < 1.0:
                raise ValueError(f"--wear-ratio = {args.wear_ratio} must be in [0, 1) (fraction of L_CD)")
            j = args.wear_stage - 1
            depth = args.wear_ratio * float(gb.stages[j].geometry().L_CD)
            gb = eqx.tree_at(lambda g: g.stages[j].wear_depth, gb, depth)
        if args.friction is not None:
            gb = eqx.tree_at(lambda g: g.friction, gb, make_friction(args.friction))
    except ValueError as e:
        sys.exit(f"gearjax: error: {e}")
    t0 = time.time()
    print(f"gearjax: simulating {args.settle + args.duration:g} s (settle {args.settle:g} s) at dt = {args.dt:g} s ...",
          file=sys.stderr)
    try:
        resp = simulate(gb, op, duration=args.duration, settle=args.settle, dt=args.dt, progress=not args.no_progress)
    except (SimulationError, ValueError) as e:
        sys.exit(f"gearjax: error: {e}")
    rep = mesh_report(resp, {"speed_rpm": speed, "load_nm": load, "oil_temp_c": temp})
    print(f"gearjax: done in {time.time() - t0:.1f} s", file=sys.stderr)
    if args.json:
        print(json.dumps(rep, indent=2))
        return
    print(f"operating point: {speed:g} rpm, {load:g} N m (output shaft), oil {temp:g} degC")
    for j in range(2):
        fm = rep["mesh_frequency_hz"][j]
        fr = rep["shaft_frequency_hz"][j]
        print(f"stage {j + 1}: f_m = {fm:.2f} Hz, f_r = {fr:.3f} Hz   amplitudes of the sensor signal (m/s^2)")
        for i in ("1", "2", "3"):
            sb = rep["sidebands"][f"stage{j + 1}"][i]
            print(f"  {i}x f_m: {rep['harmonics'][f'stage{j + 1}'][i]:10.4g}   lower sideband {sb['lower']:10.4g}   upper sideband {sb['upper']:10.4g}")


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
    p.add_argument("--wear-stage", type=int, choices=(1, 2), default=1, help="stage whose pinion is worn (default 1)")
    p.add_argument("--friction", choices=("none", "constant", "ehl"), help="friction model (default from the file: ehl)")
    p.add_argument("--duration", type=float, default=1.0, help="analysed steady-state duration (s, default 1)")
    p.add_argument("--settle", type=float, default=0.3, help="discarded start-up time (s, default 0.3)")
    p.add_argument("--dt", type=float, default=5e-6, help="integration step (s, default 5e-6)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_simulate)
    args = parser.parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    main()
