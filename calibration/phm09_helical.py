"""Calibrate a model of the PHM 2009 helical test gearbox on its 24 recordings.

Manifest `manifests/phm09_runs.toml`: 4 cases (healthy, chipped 24T, broken 24T, bent input
shaft) x 3 speeds x 2 load classes, both accelerometers; model `configs/phm09_helical.toml`
(its dimensions are assumptions, stated there).

1. Measure every run: 1x-3x mesh harmonics of both stages and their +-1 sidebands on both
   channels, order-tracked with the input tachometer, with the noise floor beside each
   line (`gearjax.workflows.rig.measure`).
2. Healthy joint fit (`RigProblem`, 6 runs x 2 channels): the mesh damping ratio, both
   stiffness densities, the eccentricities of the input pinion and of the 24T pinion (the
   healthy box's sideband sources), the mean profile and lead slope deviations of both
   pinions (a mesh excitation that does not scale with the load), the unknown helix angle (one for both stages, within
   the gearbox file's range, started from the best of a 10-point grid across it), one
   load torque per load class, and a log-gain transfer path per channel; priors from the
   manifest.
3. Leave-one-speed-out: fit the same problem (start grid included) on two speeds,
   predict the third, against the naive predictor that reuses the nearest fitted speed's
   measured amplitude; each predicted line with its standard deviation
   (`rig.prediction_sd_db`) and the share of the held-out lines within 2 sd.
4. Fault severities relative to the healthy fit: with every healthy value held, fit the
   24T pinion's breakage severity (chipped, broken and, as the baseline, healthy runs)
   and the input pinion's eccentricity (bent shaft and healthy runs), per case and speed.

Writes `results/phm09_helical.{json,md}` and four plots. Run: `python
calibration/phm09_helical.py`; the time it took is in the results page's title. The
recordings are read from `../shared/data/phm09-helical/`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import gearjax as gj
from gearjax.model.faults import ToothBreakage, with_breakage
from gearjax.workflows import rig

HERE = Path(__file__).resolve().parent
MANIFEST = HERE / "manifests" / "phm09_runs.toml"
NAMES = ("mesh_damping_ratio", "stiffness_density_n_per_mm_um_1", "stiffness_density_n_per_mm_um_2",
         "runout_pinion_um_1", "runout_pinion_um_2", "helix_angle_deg",
         # the mean profile and lead slope deviations of both pinions: an excitation with the
         # mesh period that does not scale with the load (docs/model/errors.md, "Mean slopes")
         "profile_slope_mean_pinion_um_1", "profile_slope_mean_pinion_um_2", "lead_slope_mean_pinion_um_1",
         "lead_slope_mean_pinion_um_2")
# the helix angle's loss has several minima (docs/guide/rig-calibration.md): start from the
# best of 10 values across the gearbox file's range
GRID = {"helix_angle_deg": 10}
START = {"runout_pinion_um_1": 5.0, "runout_pinion_um_2": 5.0}  # um, ASSUMED start (a grade-6 gear's order)
SPEEDS = (30.0, 40.0, 50.0)
# 0.105 s after 0.05 s at dt = 20 us: half the cost of the rig default (10 us); at the start
# values the six healthy runs' detected lines move by 0.37 dB RMS (1.5 dB at most) between the two
SETTINGS = gj.Settings(duration=0.105, settle=0.05, dt=2e-5)


def healthy_problem(man, runs, **kw):
    gb, _ = gj.load_gearbox(man.gearbox, values=START)
    pri = {n: v for n, v in man.priors.items() if n in NAMES}
    return rig.RigProblem(gb, runs, man.channels, NAMES, man.loads, pri, settings=SETTINGS,
                          uncertainty_db=man.uncertainty_db, **kw)


def severity_fits(problem, res, runs, case, name, max_iter, progress, keep=None):
    """Per speed: `name` fitted to `case`'s runs relative to the healthy fit
    (`rig.relative_runs`: the healthy model times the measured change from the healthy
    run of the same speed and load), with every healthy value held; `keep(line)`: the
    lines to fit (default all)."""
    gb = problem.gearbox_at(jnp.asarray(res.theta))
    if name.startswith("breakage"):
        gb = with_breakage(gb, ToothBreakage(0.1, "rectangular", "pinion", 0), 2)
    loads = dict(zip(problem.load_classes, np.asarray(problem.load_torques(jnp.asarray(res.theta))).tolist()))
    g = np.asarray(problem.ln_gains(jnp.asarray(res.theta)))
    healthy = [r for r in runs if r.case == "healthy"]
    out = []
    for s in SPEEDS:
        sel = rig.relative_runs(problem, res, [r for r in runs if r.case == case and r.speed_hz == s], healthy)
        if keep is not None:
            sel = [dataclasses.replace(r, lines={c: tuple(ln for ln in v if keep(ln)) for c, v in r.lines.items()})
                   for r in sel]
        p = rig.RigProblem(gb, sel, problem.channels, (name,), settings=problem.settings, transfer=problem.transfer,
                           uncertainty_db=problem.uncertainty_db, fit_loads=False, fit_transfer=False,
                           load_values=loads, transfer_values=g)
        r = rig.fit_rig(p, max_iter=max_iter, progress=progress)
        out.append({"case": case, "speed_hz": s, "value": r.values[name], "std_error": r.std_errors[name],
                    "rms_db": r.rms_db(p), "determined": r.determined[name], "at_bound": r.at_bound[name],
                    "lines": int((~p.upper).sum())})
    return out


def plots(out_dir, problem, res, holdouts, sev):
    from gearjax.workflows.plots import _pyplot

    plt = _pyplot()
    rows = rig.rig_report(problem, res)["targets"]
    labels = sorted({r["run"] for r in rows})
    fig, axes = plt.subplots(2, len(labels), figsize=(3.2 * len(labels), 6.5), constrained_layout=True, squeeze=False)
    for j, lab in enumerate(labels):
        for i, ch in enumerate(c.name for c in problem.channels):
            ax = axes[i, j]
            rr = [r for r in rows if r["run"] == lab and r["channel"] == ch]
            f = np.array([r["frequency_hz"] for r in rr])
            ax.semilogy(f, [r["measured"] for r in rr], "o", ms=4, mfc="none", color="k", label="measured")
            ax.semilogy(f, [r["fitted"] for r in rr], "x", ms=5, color="tab:red", label="fitted")
            ax.set_title(f"{lab}\n{ch}", fontsize=8)
            ax.set_xlabel("Hz", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_ylabel("line amplitude (V)")
    fig.savefig(out_dir / "phm09_healthy_fit.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6.5, 4), constrained_layout=True)
    k = problem.transfer.knots
    for i, c in enumerate(problem.channels):
        g, se = res.transfer_db[i], res.transfer_se_db[i]
        ax.semilogx(k, g, "-o", label=c.name)
        ax.fill_between(k, g - 2 * se, g + 2 * se, alpha=0.25)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|G| (dB re 1 V/N)")
    ax.set_title("fitted transfer paths (band: +-2 standard errors)")
    ax.legend()
    fig.savefig(out_dir / "phm09_transfer_path.png", dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    base = {"breakage_severity_2": (0.0, 0.0), "runout_pinion_um_1": (res.values["runout_pinion_um_1"],
                                                                      res.std_errors["runout_pinion_um_1"])}
    for ax, name, cases in ((axes[0], "breakage_severity_2", ("chipped", "broken")),
                            (axes[1], "runout_pinion_um_1", ("bent",))):
        v0, se0 = base[name]
        ax.axhspan(v0 - 2 * se0, v0 + 2 * se0, color="0.8", label="healthy fit (+-2 se)")
        ax.axhline(v0, color="0.4", lw=1)
        for n, case in enumerate(cases):
            e = [x for x in sev[name] if x["case"] == case]
            ax.errorbar(np.array([x["speed_hz"] for x in e]) + 0.6 * n, [x["value"] for x in e],
                        yerr=[2 * x["std_error"] for x in e], fmt="o", capsize=3, label=case)
        ax.set_xlabel("input speed (Hz)")
        ax.set_ylabel(name)
        ax.set_title("fitted per case and speed (bars: +-2 standard errors)", fontsize=9)
        ax.legend()
    fig.savefig(out_dir / "phm09_severities.png", dpi=110)
    plt.close(fig)
    holdout_plot(out_dir, holdouts)


def holdout_plot(out_dir, holdouts):
    """`phm09_holdout.png`: per held-out speed, the error of each detected line's prediction
    (dB) against its frequency, with its +-2 sd bar (`rig.prediction_sd_db`). From the
    stored report alone: `holdout_plot(Path("calibration/results"),
    json.load(open("calibration/results/phm09_helical.json"))["holdout"])`."""
    from gearjax.workflows.plots import _pyplot

    plt = _pyplot()
    fig, axes = plt.subplots(1, len(holdouts), figsize=(4.6 * len(holdouts), 3.8), constrained_layout=True,
                             sharey=True, squeeze=False)
    for ax, (speed, h) in zip(axes[0], holdouts.items()):
        for ch, colour in (("input_plate", "tab:blue"), ("output_plate", "tab:orange")):
            ll = [ln for ln in h["lines"] if ln["detected"] and ln["channel"] == ch]
            f = np.array([ln["frequency_hz"] for ln in ll])
            e = np.array([ln["error_db"] for ln in ll])
            sd = np.array([ln["sd_db"] for ln in ll])
            out = np.abs(e) > 2 * sd
            ax.errorbar(f[~out], e[~out], yerr=2 * sd[~out], fmt="o", ms=3, capsize=2, lw=0.8, color=colour,
                        alpha=0.7, label=f"{ch}")
            ax.errorbar(f[out], e[out], yerr=2 * sd[out], fmt="x", ms=6, capsize=2, lw=0.8, color="tab:red",
                        label="outside 2 sd" if ch == "output_plate" else None)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("line frequency (Hz)")
        ax.set_title(f"{speed} Hz held out: RMS {h['rms_db']:.1f} dB (naive {h['naive_rms_db']:.1f}), "
                     f"{100 * h['within_2sd']:.0f} % within 2 sd", fontsize=8)
    axes[0, 0].set_ylabel("predicted - measured (dB), bars +-2 sd")
    axes[0, 0].legend(fontsize=7)
    fig.savefig(out_dir / "phm09_holdout.png", dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-iter", type=int, default=10, help="iterations of the healthy and hold-out fits")
    ap.add_argument("--severity-iter", type=int, default=6, help="iterations of each severity fit")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    man = rig.load_manifest(MANIFEST)
    args.out.mkdir(parents=True, exist_ok=True)
    prog = not args.no_progress
    times = {}
    t0 = time.perf_counter()
    runs = rig.measure(man, progress=prog)
    times["measure 24 recordings"] = time.perf_counter() - t0
    healthy = [r for r in runs if r.case == "healthy"]

    t = time.perf_counter()
    p = healthy_problem(man, healthy)
    res = rig.fit_rig(p, max_iter=args.max_iter, progress=prog, start_grid=GRID)
    rep = rig.rig_report(p, res)
    times["healthy joint fit"] = time.perf_counter() - t

    t = time.perf_counter()
    holdouts = {}
    for s in SPEEDS:
        fit_runs = [r for r in healthy if r.speed_hz != s]
        held = [r for r in healthy if r.speed_hz == s]
        ph = healthy_problem(man, fit_runs, transfer=p.transfer)
        rh = rig.fit_rig(ph, max_iter=args.max_iter, progress=prog, start_grid=GRID)
        h = rig.holdout_report(ph, rh, held)
        h["fit_rms_db"] = rh.rms_db(ph)
        h["values"] = rh.values
        h["grid_best"] = float(rh.grid["values"][int(np.argmin(rh.grid["loss"])), 0])
        holdouts[f"{s:g}"] = h
    times["leave-one-speed-out (3 fits)"] = time.perf_counter() - t

    t = time.perf_counter()
    sev = {"breakage_severity_2": [], "runout_pinion_um_1": []}
    for case in ("chipped", "broken"):
        sev["breakage_severity_2"] += severity_fits(p, res, runs, case, "breakage_severity_2", args.severity_iter, prog)
    sev["runout_pinion_um_1"] += severity_fits(p, res, runs, "bent", "runout_pinion_um_1", args.severity_iter, prog)
    times["severities (9 fits)"] = time.perf_counter() - t
    seconds = time.perf_counter() - t0
    plots(args.out, p, res, holdouts, sev)
    out = {"manifest": str(MANIFEST.relative_to(HERE.parent)), "healthy": rep, "holdout": holdouts, "severities": sev,
           "seconds": seconds, "times": times}
    (args.out / "phm09_helical.json").write_text(json.dumps(out, indent=1))
    md = results_page(p, res, rep, holdouts, sev, seconds, times)
    (args.out / "phm09_helical.md").write_text("\n".join(md))
    print("\n".join(md))


def results_page(p, res, rep, holdouts, sev, seconds, times):
    md = [f"# PHM 2009 helical gearbox: calibration on 24 recordings ({seconds / 60:.1f} min)", "",
          "Written by `calibration/phm09_helical.py` from the manifest `calibration/manifests/phm09_runs.toml` and the "
          "model `calibration/configs/phm09_helical.toml` (assumed dimensions); method: "
          "docs/guide/rig-calibration.md. Line uncertainty "
          f"{p.uncertainty_db:g} dB; a line under {p.detect_ratio:g} x its noise floor is an upper bound only.", "",
          "Time per part (2-core development machine): " + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()) + ".",
          "", "## Healthy box: 6 runs, both channels", "", res.message, "",
          f"Standard errors for the fit's residual sd ({res.residual_sd_db:.2f} dB) and, beside them, for the line "
          f"uncertainty ({p.uncertainty_db:g} dB), on which 'determined' and 'held by its prior' are judged "
          "(docs/guide/rig-calibration.md, \"The report\"); every standard error below is of the first kind.", "",
          f"| parameter | value | std error | std error at {p.uncertainty_db:g} dB | determined by the data | held by its "
          "prior | on a bound |",
          "|---|---|---|---|---|---|---|"]
    for n, v in rep["parameters"].items():
        md.append(f"| {n} | {v['value']:.4g} {v['unit']} | {v['std_error']:.3g} | {v['std_error_at_uncertainty']:.3g} | "
                  f"{'yes' if v['determined'] else 'NO'} | {'yes' if v['prior_held'] else 'no'} | "
                  f"{'YES' if v['at_bound'] else 'no'} |")
    det = ~p.upper
    side = np.array([ln.sideband != 0 for ln in p.lines])
    r = res.residuals_db
    md += ["", "| lines | count | RMS residual (dB) | worst (dB) |", "|---|---|---|---|"]
    for lab, m in (("all detected", det), ("harmonics", det & ~side), ("+-1 sidebands", det & side)):
        for ci, c in enumerate(p.channels):
            mm = m & (p.channel_index == ci)
            md.append(f"| {lab}, {c.name} | {int(mm.sum())} | {np.sqrt(np.mean(r[mm] ** 2)):.2f} | "
                      f"{np.max(np.abs(r[mm])):.1f} |")
        md.append(f"| {lab}, both | {int(m.sum())} | {np.sqrt(np.mean(r[m] ** 2)):.2f} | {np.max(np.abs(r[m])):.1f} |")
    if res.grid is not None:
        md += ["", "Start grid over the helix angle (every other value at its start; the transfer path solved at each "
               "point):", "", "| helix_angle_deg | " + " | ".join(f"{v:.2f}" for v in res.grid["values"][:, 0]) + " |",
               "|---" * (1 + len(res.grid["loss"])) + "|",
               "| loss | " + " | ".join(f"{x:.4g}" for x in res.grid["loss"]) + " |"]
    md += ["", "Transfer path (dB re 1 V/N, +- one standard error) at the knots:", "",
           "| knot (Hz) | " + " | ".join(c.name for c in p.channels) + " |", "|---" * (1 + len(p.channels)) + "|"]
    for k, f in enumerate(p.transfer.knots):
        md.append(f"| {f:.0f} | " + " | ".join(f"{res.transfer_db[i, k]:.1f} +- {res.transfer_se_db[i, k]:.1f}"
                                               for i in range(len(p.channels))) + " |")
    md += ["", "## Leave one speed out", "",
           "Fit the healthy runs of two speeds, predict both load classes and channels of the third. Naive: the "
           "measured amplitude of the same line at the nearest fitted speed (same load class and channel).", "",
           "| held-out speed | lines | fit RMS (dB) | prediction RMS (dB) | naive RMS (dB) | helix (deg): grid best, "
           "fitted | prediction sd (dB) | detected held-out lines within 2 sd |", "|---|---|---|---|---|---|---|---|"]
    for s, h in holdouts.items():
        sd = [ln["sd_db"] for ln in h["lines"] if ln["detected"]]
        md.append(f"| {s} Hz | {h['n_lines']} | {h['fit_rms_db']:.2f} | {h['rms_db']:.2f} | {h['naive_rms_db']:.2f} | "
                  f"{h['grid_best']:.2f}, {h['values']['helix_angle_deg']:.2f} | {min(sd):.2f}-{max(sd):.2f} | "
                  f"{100 * h['within_2sd']:.0f} % |")
    md += ["", "Prediction sd: the fit's residual sd over its detected lines, carried to each predicted line with "
           "the parameters' and transfer path's uncertainty (`rig.prediction_sd_db`); for a model whose misfit "
           "were random, 95 % of the held-out lines would lie within 2 sd. Each line's error and its 2-sd bar: "
           "`phm09_holdout.png`."]
    md += ["", "## Fault severities relative to the healthy fit", "",
           "Every healthy value held (gearbox, loads, transfer paths); one parameter fitted per case and speed to "
           "its two runs (both load classes, both channels), relative to the healthy fit: each line's target is the "
           "healthy model's amplitude times the measured change from the healthy run of the same speed and load "
           "(`rig.relative_runs`; lines detected in both). The healthy baseline is breakage severity 0 and the "
           f"healthy fit's input-pinion eccentricity, {res.values['runout_pinion_um_1']:.3g} +- "
           f"{res.std_errors['runout_pinion_um_1']:.2g} um.", "",
           "| parameter | case | speed (Hz) | lines | value | std error | on a bound | RMS residual (dB) |",
           "|---|---|---|---|---|---|---|---|"]
    for name, rows in sev.items():
        for x in rows:
            md.append(f"| {name} | {x['case']} | {x['speed_hz']:g} | {x['lines']} | {x['value']:.4g} | "
                      f"{x['std_error']:.3g} | {'YES' if x['at_bound'] else 'no'} | {x['rms_db']:.2f} |")
    md += ["", "## Against the targets", ""]
    rms = res.rms_db(p)
    md.append(f"- Healthy joint fit RMS residual {rms:.2f} dB (target <= 3 dB): {'met' if rms <= 3 else 'NOT met'}.")
    bad = [n for n, v in rep["parameters"].items() if v["at_bound"]]
    und = [n for n, v in rep["parameters"].items() if not v["determined"]]
    md.append(f"- Fitted values on a bound: {', '.join(bad) or 'none'}; not determined by the data: "
              f"{', '.join(und) or 'none'}.")
    for s_, h in holdouts.items():
        ok = h["rms_db"] <= 6 and h["rms_db"] < h["naive_rms_db"]
        md.append(f"- Held-out {s_} Hz: prediction {h['rms_db']:.2f} dB, naive {h['naive_rms_db']:.2f} dB (target <= 6 "
                  f"dB and below naive): {'met' if ok else 'NOT met'}.")
    br = {c: [x for x in sev["breakage_severity_2"] if x["case"] == c] for c in ("chipped", "broken")}
    for c, rows in br.items():
        ok = all(x["value"] - 2 * x["std_error"] > 0 and not x["at_bound"] for x in rows)
        md.append(f"- {c} severity above the healthy baseline (0) by 2 se at every speed: {'met' if ok else 'NOT met'} "
                  "(" + ", ".join(f"{x['speed_hz']:g} Hz {x['value']:.3g} +- {x['std_error']:.2g}" for x in rows) + ").")
    ok = all(b["value"] > c["value"] for b, c in zip(br["broken"], br["chipped"]))
    md.append(f"- broken above chipped at every speed: {'met' if ok else 'NOT met'}.")
    v0, se0 = res.values["runout_pinion_um_1"], res.std_errors["runout_pinion_um_1"]
    rows = sev["runout_pinion_um_1"]
    ok = all(x["value"] - 2 * x["std_error"] > v0 + 2 * se0 for x in rows)
    md.append(f"- bent-shaft input-pinion eccentricity above the healthy fit's ({v0:.3g} +- {se0:.2g} um), 2-se intervals "
              f"apart, at every speed: {'met' if ok else 'NOT met'} (" +
              ", ".join(f"{x['speed_hz']:g} Hz {x['value']:.3g} +- {x['std_error']:.2g}" for x in rows) + ").")
    md.append(f"- Whole script {seconds / 60:.1f} min (target <= 15 min): {'met' if seconds <= 900 else 'NOT met'}.")
    md += ["", "## What limits the fit: the load classes", "",
           "The High and Low runs of one speed differ line by line far more than a repeat does (two repeats of one "
           "PHM09 run differ by up to 2.6 dB). Over the lines detected in both runs of a speed (both channels):", "",
           "| lines | pairs | mean High - Low (dB) | sd of High - Low (dB) |", "|---|---|---|---|"]
    for lab, d in load_differences(p.runs).items():
        md.append(f"| {lab} | {len(d)} | {np.mean(d):+.2f} | {np.std(d):.2f} |")
    md += ["", "A model in which a load class shifts every line by one factor can at best leave half that sd as its "
           "RMS residual; the model's lines must follow the load line by line to do better.", "",
           "`calibration/phm09_limits.py` (results/phm09_limits.md) tries changes of the model form against "
           "this (each load class fitted alone, another sensor axis, the floor between the lines as evidence of the "
           "transfer path; with the physics held, looser and stiffer transfer paths and a sensor reading a fitted mix "
           "of the bearing forces) and fits the fault severities to the sidebands of the faulty gear's mesh only.",
           ""]
    return md


def load_differences(runs) -> dict:
    """High - Low dB per line detected in both runs of one speed, harmonics and sidebands."""
    out = {"harmonics": [], "+-1 sidebands": []}
    for s in SPEEDS:
        hi = [r for r in runs if r.speed_hz == s and r.load == "High"]
        lo = [r for r in runs if r.speed_hz == s and r.load == "Low"]
        if not (hi and lo):
            continue
        for ch in hi[0].lines:
            for a, b in zip(hi[0].lines[ch], lo[0].lines[ch]):
                if a.amplitude > 2 * a.floor and b.amplitude > 2 * b.floor:
                    out["harmonics" if a.sideband == 0 else "+-1 sidebands"].append(20 * np.log10(a.amplitude / b.amplitude))
    return {k: np.array(v) for k, v in out.items() if v}


if __name__ == "__main__":
    main()
