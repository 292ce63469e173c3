"""What limits the PHM 2009 healthy fit: changes of the model form, tried and measured.

The healthy joint fit of `phm09_helical.py` leaves 6.8 dB RMS (target 3 dB). This script
asks whether the model form the fit assumes is what stops it, one assumption at a time,
on the six healthy recordings (both channels, the same lines, settings, priors, start grid
and iterations as `phm09_helical.py`):

1. **One model for both load classes.** The High and Low runs are fitted apart, each
   with every parameter and its own transfer paths: the residual then bounds what any
   mechanism that makes the lines follow the load class (a load-dependent stiffness, a
   per-class transfer path) could gain over the joint fit. And the joint fit once more
   with the load priors tight and in the order the classes are named (High 25 +- 5,
   Low 10 +- 4 N m, `ORDERED_LOADS`): the joint fit puts the Low class above the High one.
2. **The sensor axis.** Each channel reads the bearing force along the line of action
   (`y`). An accelerometer on a retaining plate may sit at another angle in the
   transverse plane: the fit is repeated with the channels reading `x` (the
   off-line-of-action direction), and `cos a y + sin a x` at a = +45 and -45 deg. (The
   axial bearing force of a helical mesh is tan(beta) times the line-of-action one in this
   model, so an axial sensor reads the same lines as `y`.)
3. **The floor between the lines as evidence of the transfer path.** A housing resonance
   raises the broadband floor and the lines near it alike. The fine structure of the
   floor (the 1/12-octave median of each recording's Welch spectrum, less a quadratic
   trend in log frequency) is correlated with the joint fit's residuals, once from the
   line's own recording and once from the recordings at the other speeds (which hold no
   line at that frequency): only the second is evidence of the housing, since a strong
   line raises its own recording's floor through its skirts.

4. **Fault severities from the lines the fault modulates.** `phm09_helical.py` fits each
   fault parameter to every line of its case relative to the healthy fit; here only to
   the +-1 sidebands of the faulty gear's mesh at its shaft rate (stage 2 for the 24T
   pinion's breakage, stage 1 for the bent input shaft's eccentricity), the signature a
   condition-monitoring engineer reads, so that the lines a rebuild changes for other
   reasons do not enter.

5. **Freedoms beyond the physics, with the physics held.** With every gearbox parameter
   and load at the joint fit, the bearing forces are simulated once
   (`RigProblem.bearing_force_phasors`) and two parts of the measurement model are made
   more flexible, each scored on the fit and on leave-one-speed-out predictions (the
   freedom refitted on two speeds, the physics still held): the transfer path, over
   `KNOTS` x `SMOOTHNESS_DB` (knots and the sd of its second differences); and the sensor,
   reading besides its own body's `y` a fitted real-weighted sum of more bearing-force
   components (`MIXES`: the other bodies' `y`, or all 12), a retaining plate that feels
   every bearing of the housing, in phase or in antiphase.

It also sets the data's response to the load class beside the model's, per channel: the
change High - Low of each harmonic detected in both runs, and its difference between the
two channels (a transfer path shared by the load classes cancels from both).

Writes `results/phm09_limits.{json,md}`. Run: `python calibration/phm09_limits.py` (17-20
minutes on the 2-core development machine, whose speed drifts: the page's title has the
time of the whole run, 19.9 min in the stored one, and section 5 its own, 148 s of it);
`--only-held-physics` runs study 5 alone from the joint fit stored in the JSON and adds it
there (2.5 min with the measuring; the title's time stays the stored run's).
The recordings are read from `../shared/data/phm09-helical/`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import phm09_helical as ph

import gearjax as gj
from gearjax._progress import progress_bar
from gearjax.files.recording import load_recording
from gearjax.model.errors import gear_tolerances
from gearjax.model.gearbox import TRANSLATION_NAMES
from gearjax.workflows import rig

HERE = Path(__file__).resolve().parent
AXES = {"x": 90.0, "+45 deg": 45.0, "-45 deg": -45.0}  # sensor axis from y toward x (deg)
# (start, prior mean, prior sd) in N m: ASSUMED, the named order with sds of a fifth to 0.4
# of the means, so that a fit against that order has to pay for it
ORDERED_LOADS = {"High": (25.0, 25.0, 5.0), "Low": (10.0, 10.0, 4.0)}


def _fit(man, runs, max_iter, progress):
    p = ph.healthy_problem(man, runs)
    t = time.perf_counter()
    res = rig.fit_rig(p, max_iter=max_iter, progress=progress, start_grid=ph.GRID)
    r, det = res.residuals_db, ~p.upper
    out = {"seconds": time.perf_counter() - t, "rms_db": res.rms_db(p), "lines": int(det.sum()),
           "iterations": res.iterations, "values": res.values, "std_errors": res.std_errors,
           "undetermined": [n for n, v in res.determined.items() if not v],
           "at_bound": [n for n, v in res.at_bound.items() if v],
           "rms_db_per_channel": {c.name: float(np.sqrt(np.mean(r[det & (p.channel_index == i)] ** 2)))
                                  for i, c in enumerate(p.channels)},
           "prior_z": {n: (res.values[n] - m) / sd for n, (m, sd) in p.priors.items()}}
    return p, res, out


KNOTS = (4, 6, 8, 12, 16)  # transfer-path knots over the lines' band (phm09_helical.py: 8)
SMOOTHNESS_DB = (1.0, 3.0, 10.0, 30.0)  # sd of each second difference (phm09_helical.py: 3 dB)
BODIES = ("p1", "g1", "p2", "g2")
MIXES = {"the other bodies' y": [f"y_{b}" for b in BODIES],
         "all 12 components": [f"{a}_{b}" for b in BODIES for a in "xyz"]}


def _held_la(p, q, Z, Wc):
    """ln model amplitudes (N,) of problem q's targets from the joint problem p's phasors Z
    (S, 12, L) and channel weights Wc (C, 12)."""
    assert q.specs == p.specs
    si = np.array([p.sim_keys.index(q.sim_keys[s]) for s in q.sim_index])
    return np.log(np.abs(np.sum(Z[si, :, q.spec_index] * Wc[q.channel_index], axis=1)) + 1e-300)


def _held_res(q, la, g=None):
    """dB residuals (N,) of q's targets at ln amplitudes la (`RigProblem.line_residuals_db`),
    the transfer path solved (or g); and the ln-gains."""
    g = q.solve_transfer(la) if g is None else g
    return q.line_residuals_db(la, g)[0], g


def _rms(q, r):
    return float(np.sqrt(np.mean(r[~q.upper] ** 2)))


def _fit_mix(p, q, Z, comps, starts, seed=0):
    """The real weights on `comps` of each channel (its own `force` held), fitted to q's
    lines by Levenberg-Marquardt from zero and `starts - 1` random starts (sd 1); the
    transfer path solved at every trial. **Returns** (Wc, weights by channel and component)."""
    from scipy.optimize import least_squares

    base = p._Wc
    free = [(c, TRANSLATION_NAMES.index(n)) for c in range(len(p.channels)) for n in comps
            if base[c, TRANSLATION_NAMES.index(n)] == 0]

    def W_of(x):
        W = base.copy()
        for k, (c, i) in enumerate(free):
            W[c, i] = x[k]
        return W

    def f(x):
        return _held_res(q, _held_la(p, q, Z, W_of(x)))[0] / q.uncertainty_db

    rng, best = np.random.default_rng(seed), None
    for s in range(starts):
        o = least_squares(f, np.zeros(len(free)) if s == 0 else rng.normal(0.0, 1.0, len(free)), method="lm",
                          max_nfev=200 * (len(free) + 1))
        best = o if best is None or o.cost < best.cost else best
    W = W_of(best.x)
    return W, {ch.name: {TRANSLATION_NAMES[i]: float(W[c, i]) for cc, i in free if cc == c}
               for c, ch in enumerate(p.channels)}


def held_physics(man, runs, p, theta, progress) -> dict:
    """Study 5 (module docstring): `p` the joint problem, `theta` its fit."""
    Z = p.bearing_force_phasors(theta)
    speeds = sorted({r.speed_hz for r in runs})

    def split(s, **kw):  # the joint problem's knots unless kw has others, as phm09_helical.py's hold-outs
        kw = {"transfer": p.transfer, **kw}
        fit = ph.healthy_problem(man, [r for r in runs if r.speed_hz != s], **kw)
        held = ph.healthy_problem(man, [r for r in runs if r.speed_hz == s], transfer=fit.transfer,
                                  **{k: v for k, v in kw.items() if k != "transfer"})
        return fit, held

    transfer = []
    bar = progress_bar(progress, len(KNOTS) * len(SMOOTHNESS_DB), "transfer paths")
    for K in KNOTS:
        for sd in SMOOTHNESS_DB:
            kw = dict(transfer=rig.TransferPath.spanning(p.frequency, n_knots=K), smoothness_db=sd)
            q = ph.healthy_problem(man, runs, **kw)
            row = {"knots": K, "smoothness_db": sd, "fit_rms_db": _rms(q, _held_res(q, _held_la(p, q, Z, p._Wc))[0]),
                   "holdout_rms_db": {}}
            for s in speeds:
                fit, held = split(s, **kw)
                g = fit.solve_transfer(_held_la(p, fit, Z, p._Wc))
                row["holdout_rms_db"][f"{s:g}"] = _rms(held, _held_res(held, _held_la(p, held, Z, p._Wc), g)[0])
            transfer.append(row)
            bar.update(1)
    bar.close()
    mixes = {"own y only (as phm09_helical.py)": {"fit_rms_db": _rms(p, _held_res(p, _held_la(p, p, Z, p._Wc))[0]),
                                                   "holdout_rms_db": {}, "weights": {}}}
    for s in speeds:
        fit, held = split(s)
        g = fit.solve_transfer(_held_la(p, fit, Z, p._Wc))
        mixes["own y only (as phm09_helical.py)"]["holdout_rms_db"][f"{s:g}"] = _rms(
            held, _held_res(held, _held_la(p, held, Z, p._Wc), g)[0])
    for name, comps in MIXES.items():
        t = time.perf_counter()
        starts = 6 if len(comps) <= 4 else 3
        W, weights = _fit_mix(p, p, Z, comps, starts)
        row = {"fit_rms_db": _rms(p, _held_res(p, _held_la(p, p, Z, W))[0]), "weights": weights, "holdout_rms_db": {}}
        for s in speeds:
            fit, held = split(s)
            Wf, _ = _fit_mix(p, fit, Z, comps, starts)
            g = fit.solve_transfer(_held_la(p, fit, Z, Wf))
            row["holdout_rms_db"][f"{s:g}"] = _rms(held, _held_res(held, _held_la(p, held, Z, Wf), g)[0])
        row["seconds"] = time.perf_counter() - t
        mixes[name] = row
    return {"transfer": transfer, "mixes": mixes}


def _with_axis(man, deg):
    a = math.radians(deg)
    chans = []
    for c in man.channels:
        (b,) = {k.split("_", 1)[1] for k in c.force}  # the body the manifest's channel reads
        f = {k: w for k, w in ((f"y_{b}", math.cos(a)), (f"x_{b}", math.sin(a))) if abs(w) > 1e-12}
        chans.append(dataclasses.replace(c, force=f))
    return dataclasses.replace(man, channels=tuple(chans))


def floor_spectra(man, runs, nperseg=2**14):
    """{(file, channel): (f, floor dB)}: the 1/12-octave median of each recording's Welch
    power spectrum (dB re 1 V^2/Hz)."""
    out = {}
    for r in runs:
        rec = load_recording(man.data / r.file, fs=man.fs, tach_channel=man.tach_channel, ppr=man.ppr,
                             channels=[c.column for c in man.channels])
        for ci, ch in enumerate(man.channels):
            f, P = gj.welch_spectrum(np.asarray(rec.channel(ci)), man.fs, nperseg=nperseg)
            f, db = np.asarray(f), 10 * np.log10(np.asarray(P) + 1e-300)
            keep = f > 100.0
            f, db = f[keep], db[keep]
            lo, hi = np.searchsorted(f, f * 2 ** (-1 / 24)), np.searchsorted(f, f * 2 ** (1 / 24))
            out[(r.file, ch.name)] = (f, np.array([np.median(db[a:max(b, a + 1)]) for a, b in zip(lo, hi)]))
    return out


def floor_evidence(runs, rows, spectra) -> dict:
    """Correlation of the detrended floor at each detected line (own recording / the
    other speeds' recordings) with measured - fitted (dB), per channel and load class."""
    by_file = {r.file: r for r in runs}
    out = {}
    for ch in sorted({t["channel"] for t in rows}):
        for ld in ("High", "Low"):
            rr = [t for t in rows if t["channel"] == ch and not t["upper_bound"] and by_file[t["file"]].load == ld]
            f = np.array([t["frequency_hz"] for t in rr])
            miss = np.array([-t["residual_db"] for t in rr])
            own = np.array([np.interp(t["frequency_hz"], *spectra[(t["file"], ch)]) for t in rr])
            other = np.array([np.mean([np.interp(t["frequency_hz"], *spectra[(r.file, ch)]) for r in runs
                                       if r.speed_hz != by_file[t["file"]].speed_hz]) for t in rr])
            A = np.vstack([np.ones_like(f), np.log(f), np.log(f) ** 2]).T

            def detrend(y):
                return y - A @ np.linalg.lstsq(A, y, rcond=None)[0]

            o, x = detrend(own), detrend(other)
            out[f"{ch} {ld}"] = {"lines": len(rr), "corr_own": float(np.corrcoef(o, miss)[0, 1]),
                                 "corr_other_speeds": float(np.corrcoef(x, miss)[0, 1]),
                                 "slope_other_speeds": float(np.polyfit(x, miss, 1)[0]),
                                 "sd_other_speeds_db": float(np.std(x))}
    return out


def load_response(rows) -> list:
    """Per speed and harmonic detected in both load classes on both channels: High - Low
    (dB) measured and fitted on each channel."""
    key = {}
    for t in rows:
        if t["sideband"] == 0:
            speed, load = t["run"].split()[1], t["run"].split()[-1]
            key.setdefault((speed, t["stage"], t["harmonic"]), {})[(t["channel"], load)] = t
    out = []
    for (speed, st, h), d in sorted(key.items(), key=lambda kv: (float(kv[0][0]), kv[0][1], kv[0][2])):
        if len(d) < 4 or any(t["upper_bound"] for t in d.values()):
            continue
        row = {"speed_hz": float(speed), "stage": st, "harmonic": h}
        for ch in ("input_plate", "output_plate"):
            hi, lo = d[(ch, "High")], d[(ch, "Low")]
            row[f"measured_{ch}"] = 20 * math.log10(hi["measured"] / lo["measured"])
            row[f"fitted_{ch}"] = 20 * math.log10(hi["fitted"] / lo["fitted"])
        out.append(row)
    return out


def page(out) -> list:
    j = out["joint"]
    md = [f"# PHM 2009 helical gearbox: what limits the healthy fit ({out['seconds'] / 60:.1f} min)", "",
          "Written by `calibration/phm09_limits.py` (what each study does is in its docstring) on the six healthy "
          "recordings, both channels, with the settings, priors, start grid and iterations of "
          "`calibration/phm09_helical.py`.", "",
          "## 1. One model for both load classes, and the sensor axis", "",
          "| fit | detected lines | RMS residual (dB) | input_plate / output_plate (dB) | iterations | seconds | "
          "values outside 3 prior sd | not determined |", "|---|---|---|---|---|---|---|---|"]
    for name, f in [("joint (as phm09_helical.py)", j)] + list(out["variants"].items()):
        far = [f"{n} {f['values'][n]:.3g} ({z:+.1f} sd)" for n, z in f["prior_z"].items() if abs(z) > 3]
        ch = f["rms_db_per_channel"]
        md.append(f"| {name} | {f['lines']} | {f['rms_db']:.2f} | {ch['input_plate']:.2f} / {ch['output_plate']:.2f} | "
                  f"{f['iterations']} | {f['seconds']:.0f} | {', '.join(far) or 'none'} | "
                  f"{', '.join(f['undetermined']) or 'none'} |")
    names = list(j["values"])
    md += ["", "Fitted values:", "", "| fit | " + " | ".join(names) + " |", "|---" * (1 + len(names)) + "|"]
    for name, f in [("joint", j)] + list(out["variants"].items()):
        md.append(f"| {name} | " + " | ".join(f"{f['values'][n]:.3g}" if n in f["values"] else "-" for n in names)
                  + " |")
    lo = min(out["variants"][k]["rms_db"] for k in ("High runs alone", "Low runs alone"))
    hi = max(out["variants"][k]["rms_db"] for k in ("High runs alone", "Low runs alone"))
    ax = [out["variants"][f"sensor axis {k}"]["rms_db"] for k in AXES]
    od = out["variants"]["loads in the named order"]
    n_fall, n_fit_fall = (sum(r[f"{w}_{c}"] < 0 for r in out["load_response"] for c in ("input_plate", "output_plate"))
                          for w in ("measured", "fitted"))
    gb, _ = gj.load_gearbox(rig.load_manifest(ph.MANIFEST).gearbox)
    e10 = {j + 1: gear_tolerances(st, "pinion", 10)["F_rT"] / 2 for j, st in enumerate(gb.stages)}
    ecc = [f"{name}: {n} {v:.3g}" for name, f in out["variants"].items() for n, v in f["values"].items()
           if n.startswith("runout_pinion_um_") and v > e10[int(n[-1])]]
    md += ["", f"- Fitted apart, each load class with every parameter of this fit and transfer paths of its own, the "
           f"fit leaves {lo:.2f}-{hi:.2f} dB. Letting any of these follow the load class cannot bring the joint fit "
           "to 3 dB, since the joint fit cannot do better than the two separate ones: a change of the model form "
           "has to lower the residual at a single load first.",
           f"- The joint fit puts the Low class above the High one ({j['values']['load_nm[Low]']:.3g} against "
           f"{j['values']['load_nm[High]']:.3g} N m). With tight load priors in the named order (High "
           f"{ORDERED_LOADS['High'][1]:g} +- {ORDERED_LOADS['High'][2]:g}, Low {ORDERED_LOADS['Low'][1]:g} +- "
           f"{ORDERED_LOADS['Low'][2]:g} N m) it ends at High {od['values']['load_nm[High]']:.3g} "
           f"({(od['values']['load_nm[High]'] - ORDERED_LOADS['High'][1]) / ORDERED_LOADS['High'][2]:+.1f} sd) "
           f"and Low {od['values']['load_nm[Low]']:.3g} N m "
           f"({(od['values']['load_nm[Low]'] - ORDERED_LOADS['Low'][1]) / ORDERED_LOADS['Low'][2]:+.1f} sd), "
           f"{od['rms_db']:.2f} dB: in this model the data ask for more load in the Low runs. Of the measured "
           f"High - Low of the harmonics in section 2, {n_fall} of {2 * len(out['load_response'])} are negative; "
           f"the joint fit's model, with its High load below the Low one, makes {n_fit_fall} of them negative.",
           f"- A sensor axis off the line of action leaves {min(ax):.2f}-{max(ax):.2f} dB against {j['rms_db']:.2f}.",
           "- Pinion eccentricities beyond ISO 1328-1's runout tolerance at grade 10 (e = F_r / 2: "
           f"{e10[1]:.1f} and {e10[2]:.1f} um for the two pinions), in um: {'; '.join(ecc) or 'none'}. The joint "
           f"fit's are {j['values']['runout_pinion_um_1']:.3g} and {j['values']['runout_pinion_um_2']:.3g} um. What "
           "the variants gain, they gain with values a test gearbox would not have.",
           "", "## 2. The load response, measured and fitted", "",
           "High - Low (dB) of each harmonic detected in all four runs of a speed (both load classes, both "
           "channels); fitted: the joint fit's model. A transfer path shared by the load classes cancels from each "
           "column, and the last two columns are input - output.", "",
           "| speed (Hz) | line | measured, input | measured, output | fitted, input | fitted, output | "
           "measured in - out | fitted in - out |", "|---|---|---|---|---|---|---|---|"]
    for r in out["load_response"]:
        mi, mo, fi, fo = (r[f"{a}_{c}"] for a in ("measured", "fitted") for c in ("input_plate", "output_plate"))
        md.append(f"| {r['speed_hz']:g} | stage {r['stage']} {r['harmonic']}x | {mi:+.1f} | {mo:+.1f} | {fi:+.1f} | "
                  f"{fo:+.1f} | {mi - mo:+.1f} | {fi - fo:+.1f} |")
    lr = out["load_response"]
    dm = np.array([r["measured_input_plate"] - r["measured_output_plate"] for r in lr])
    dfit = np.array([r["fitted_input_plate"] - r["fitted_output_plate"] for r in lr])
    md += ["", f"Over these {len(lr)} harmonics the measured input - output difference has an sd of {np.std(dm):.1f} dB "
           f"(range {dm.min():+.1f} to {dm.max():+.1f}), the fitted one {np.std(dfit):.1f} dB "
           f"({dfit.min():+.1f} to {dfit.max():+.1f}).", "",
           "## 3. The floor between the lines", "",
           "Correlation of the detrended floor at each detected line with measured - fitted (dB) of the joint fit:", "",
           "| channel, load | lines | own recording | other speeds' recordings | slope, other speeds (dB/dB) | "
           "sd of the detrended floor, other speeds (dB) |", "|---|---|---|---|---|---|"]
    for k, v in out["floor_evidence"].items():
        md.append(f"| {k} | {v['lines']} | {v['corr_own']:+.2f} | {v['corr_other_speeds']:+.2f} | "
                  f"{v['slope_other_speeds']:+.2f} | {v['sd_other_speeds_db']:.1f} |")
    co = [v["corr_other_speeds"] for v in out["floor_evidence"].values()]
    cw = [v["corr_own"] for v in out["floor_evidence"].values()]
    sd = [v["sd_other_speeds_db"] for v in out["floor_evidence"].values()]
    md += ["", f"The other speeds' floor, the evidence of the housing, correlates {min(co):+.2f} to {max(co):+.2f} with "
           f"what the fit misses, and its fine structure is small ({min(sd):.1f}-{max(sd):.1f} dB sd at 1/12-octave "
           "resolution against residuals of about 7 dB). The floor of the line's own recording correlates "
           f"{min(cw):+.2f} to {max(cw):+.2f}: a line the model misses upward raises its own recording's floor, so "
           "that floor is not independent evidence. Shaping the transfer path by the floor would add little the "
           "smooth path lacks.", "",
           "## 4. Fault severities from the lines the fault modulates", "",
           "As in `phm09_helical.py` (every healthy value held, each case's runs relative to the healthy fit), but "
           "fitted only to the +-1 sidebands of the faulty gear's mesh: stage 2 for the 24T pinion's breakage "
           "(baseline 0), stage 1 for the bent input shaft's eccentricity (baseline: the healthy fit's, "
           f"{out['healthy_runout_pinion_um_1'][0]:.3g} +- {out['healthy_runout_pinion_um_1'][1]:.2g} um).", "",
           "| parameter | case | speed (Hz) | lines | value | std error | on a bound | RMS residual (dB) |",
           "|---|---|---|---|---|---|---|---|"]
    for name, rows in out["signature_severities"].items():
        for x in rows:
            md.append(f"| {name} | {x['case']} | {x['speed_hz']:g} | {x['lines']} | {x['value']:.4g} | "
                      f"{x['std_error']:.3g} | {'YES' if x['at_bound'] else 'no'} | {x['rms_db']:.2f} |")
    br = out["signature_severities"]["breakage_severity_2"]
    sep = [x for x in br if x["value"] - 2 * x["std_error"] > 0 and not x["at_bound"]]
    md += ["", f"{len(sep)} of the {len(br)} breakage fits lie 2 standard errors above the baseline "
           "(" + ", ".join(f"{x['case']} {x['speed_hz']:g} Hz" for x in sep) + "); fitting the signature alone "
           "does not separate the faults from the healthy build at every speed either.", ""]
    if "held_physics" in out:
        md += held_physics_page(out["held_physics"], out["joint"])
    return md


def held_physics_page(hp, joint) -> list:
    speeds = list(hp["mixes"]["own y only (as phm09_helical.py)"]["holdout_rms_db"])
    md = ["## 5. Freedoms beyond the physics, with the physics held", "",
          f"({hp['seconds']:.0f} s.) Every gearbox parameter and load held at the joint fit; the bearing forces "
          "simulated once. Fit: RMS "
          "residual of the detected lines, the transfer path (and the sensor's weights) fitted to all six runs. "
          "Held out: the same refitted to the runs of the two other speeds and the held speed predicted (the knots "
          "over the band of all six runs, as in phm09_helical.py's hold-outs). The held physics was fitted to all six "
          "runs, so a held-out figure here is not a prediction: it scores how well the freedom carries from two "
          "speeds to the third.", "",
          "Transfer path (phm09_helical.py: 8 knots, 3 dB):", "",
          "| knots | sd of second differences (dB) | fit RMS (dB) | " + " | ".join(f"held out {s} Hz (dB)" for s in speeds)
          + " |", "|---" * (3 + len(speeds)) + "|"]
    for r in hp["transfer"]:
        md.append(f"| {r['knots']} | {r['smoothness_db']:g} | {r['fit_rms_db']:.2f} | "
                  + " | ".join(f"{r['holdout_rms_db'][s]:.2f}" for s in speeds) + " |")
    md += ["", "The sensor's reading (each channel its own body's y, weight 1, plus fitted real weights):", "",
           "| sensor | fit RMS (dB) | " + " | ".join(f"held out {s} Hz (dB)" for s in speeds) + " | fitted weights |",
           "|---" * (3 + len(speeds)) + "|"]
    for name, r in hp["mixes"].items():
        w = "; ".join(f"{c}: " + ", ".join(f"{k} {v:+.3g}" for k, v in ws.items()) for c, ws in r["weights"].items())
        md.append(f"| {name} | {r['fit_rms_db']:.2f} | " + " | ".join(f"{r['holdout_rms_db'][s]:.2f}" for s in speeds)
                  + f" | {w or '-'} |")
    fits = [r["fit_rms_db"] for r in hp["transfer"]]
    held = [max(r["holdout_rms_db"].values()) for r in hp["transfer"]]
    mixes = [r["fit_rms_db"] for name, r in hp["mixes"].items() if r["weights"]]
    md += ["", f"- Over {len(fits)} transfer paths from {min(r['knots'] for r in hp['transfer'])} to "
           f"{max(r['knots'] for r in hp['transfer'])} knots, stiff to loose, the fit leaves {min(fits):.2f}-"
           f"{max(fits):.2f} dB against the joint fit's {joint['rms_db']:.2f} (worst held-out speed "
           f"{min(held):.2f}-{max(held):.2f} dB): the smooth path is not what the fit lacks, and a looser one "
           "predicts worse.",
           f"- A sensor that reads a fitted mix of the bearing forces leaves {min(mixes):.2f}-{max(mixes):.2f} dB, "
           "the mix of all 12 components with weights of a size no retaining plate would give: the sensor's "
           "reading is not what the fit lacks either. What it lacks is in the simulated lines themselves: their "
           "pattern over speed and load (sections 1 and 2).", ""]
    return md


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-iter", type=int, default=10, help="iterations of every fit")
    ap.add_argument("--severity-iter", type=int, default=6, help="iterations of each severity fit")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--only-held-physics", action="store_true",
                    help="run study 5 alone from the joint fit in the stored JSON and add it there")
    args = ap.parse_args(argv)
    prog = not args.no_progress
    t0 = time.perf_counter()
    man = rig.load_manifest(ph.MANIFEST)
    if args.only_held_physics:
        return only_held_physics(man, args.out, prog)
    every = rig.measure(man, progress=prog)
    runs = [r for r in every if r.case == "healthy"]
    p, res, joint = _fit(man, runs, args.max_iter, prog)
    t = time.perf_counter()
    held = held_physics(man, runs, p, res.theta, prog)
    held["seconds"] = time.perf_counter() - t
    signature = {}
    for name, cases, stage in (("breakage_severity_2", ("chipped", "broken"), 2), ("runout_pinion_um_1", ("bent",), 1)):
        signature[name] = [x for case in cases for x in ph.severity_fits(
            p, res, every, case, name, args.severity_iter, prog, keep=lambda ln, s=stage: ln.stage == s and ln.sideband != 0)]
    baseline = {"runout_pinion_um_1": [res.values["runout_pinion_um_1"], res.std_errors["runout_pinion_um_1"]]}
    rows = rig.rig_report(p, res)["targets"]
    variants = {}
    for ld in ("High", "Low"):
        variants[f"{ld} runs alone"] = _fit(man, [r for r in runs if r.load == ld], args.max_iter, prog)[2]
    variants["loads in the named order"] = _fit(dataclasses.replace(man, loads=ORDERED_LOADS), runs, args.max_iter,
                                                prog)[2]
    for k, deg in AXES.items():
        variants[f"sensor axis {k}"] = _fit(_with_axis(man, deg), runs, args.max_iter, prog)[2]
    out = {"joint": joint, "variants": variants, "load_response": load_response(rows),
           "floor_evidence": floor_evidence(runs, rows, floor_spectra(man, runs)), "signature_severities": signature,
           "healthy_runout_pinion_um_1": baseline["runout_pinion_um_1"], "held_physics": held}
    out["seconds"] = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "phm09_limits.json").write_text(json.dumps(out, indent=1))
    md = page(out)
    (args.out / "phm09_limits.md").write_text("\n".join(md))
    print("\n".join(md))


def only_held_physics(man, out_dir, progress):
    """Study 5 from the joint fit stored in `out_dir`/phm09_limits.json (its values give
    theta exactly), added to that JSON and page; the page's time stays the stored run's."""
    path = out_dir / "phm09_limits.json"
    out = json.loads(path.read_text())
    runs = [r for r in rig.measure(man, select=lambda e: e["case"] == "healthy", progress=progress)]
    p = ph.healthy_problem(man, runs)
    v = out["joint"]["values"]
    theta = np.array([q.to_theta(v[q.name]) for q in p._params] + [math.log(v[f"load_nm[{c}]"]) for c in p.load_classes]
                     + [0.0] * p.n_transfer)
    t = time.perf_counter()
    out["held_physics"] = held_physics(man, runs, p, theta, progress)
    out["held_physics"]["seconds"] = time.perf_counter() - t
    path.write_text(json.dumps(out, indent=1))
    md = page(out)
    (out_dir / "phm09_limits.md").write_text("\n".join(md))
    print("\n".join(held_physics_page(out["held_physics"], out["joint"])))


if __name__ == "__main__":
    main()
