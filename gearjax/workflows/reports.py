"""Reports: the JSON layouts that the command line prints and the scripts save, built
from library results (geometry, simulated and measured mesh lines, linear modes, a
calibration), and their text form."""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import parameters
from ..model.modal import linearize, modes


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
    (`gearjax.signal.spectrum.MeshLines`, one sideband order; null when `with_floor` is False).

    A line the analysis cannot tell from noise is null, never a value, with the reason:
    sidebands the window does not resolve (`MeshLines.sideband_bins` below
    `RESOLVED_BINS`); when the floor is known, any line at or below its noise floor (the
    same estimator reads noise that high); and a sideband at or below its harmonic's
    leakage (the harmonic times `hann_sidelobe` at the sideband's distance in bins). A
    sideband's reason is under its "unresolved" and the level it lies under under
    "below"; a harmonic's reason under the report's "unresolved_harmonics"."""
    from ..signal.spectrum import RESOLVED_BINS, hann_sidelobe

    harm, side = np.asarray(lines.harmonics), np.asarray(lines.sidebands)
    hf, sf = np.asarray(lines.harmonic_floor), np.asarray(lines.sideband_floor)
    S, n_h = harm.shape
    bins = None if lines.sideband_bins is None else np.asarray(lines.sideband_bins)[:, 0]
    unresolved = {}  # stage index -> why its first-order sidebands are not values
    for j in range(S if bins is not None else 0):
        if not bins[j] >= RESOLVED_BINS:
            unresolved[j] = (f"unresolved: the sidebands lie {bins[j]:.3g} frequency bins from their harmonic, and the "
                             f"Hann window separates lines only {RESOLVED_BINS:g} bins apart; analyse a window at least "
                             f"{RESOLVED_BINS / bins[j]:.3g} times longer")

    def below(a, f, leak=0.0, h=1.0):  # why a line is not a value: at or below its floor, or its harmonic h's leakage
        f = f if with_floor and np.isfinite(f) and f > 0 else 0.0
        if f >= leak and f > 0 and not a > f:
            return (f"below the noise floor ({f:.3g} {units}): the line cannot be told from noise or from a stronger "
                    "line's leakage; a longer record lowers the floor")
        if leak > f and not a > leak:
            return (f"below the leakage of its harmonic ({leak:.3g} {units}, the Hann window's sidelobe envelope "
                    f"{leak / max(h, 1e-300):.2g} of it): the line cannot be told from that leakage; a "
                    "longer window lowers it")
        return None

    harmonics, sidebands, why_h = {}, {}, {}
    for j in range(S):
        st = f"stage{j + 1}"
        harmonics[st], sidebands[st] = {}, {}
        for i in range(n_h):
            k = str(i + 1)
            why = below(harm[j, i], hf[j, i])
            harmonics[st][k] = None if why else float(harm[j, i])
            if why:
                why_h.setdefault(st, {})[k] = why
            if j in unresolved:
                sidebands[st][k] = {"lower": None, "upper": None, "unresolved": unresolved[j]}
                continue
            leak = float(harm[j, i]) * float(hann_sidelobe(bins[j])) if bins is not None else 0.0
            sb, reasons, levels = {}, [], {}
            for n, side_name in enumerate(("lower", "upper")):
                w = below(side[j, i, 0, n], sf[j, i, 0, n], leak, float(harm[j, i]))
                sb[side_name] = None if w else float(side[j, i, 0, n])
                if w:
                    reasons.append(f"{side_name}: {w}")
                    fl = float(sf[j, i, 0, n]) if with_floor and np.isfinite(sf[j, i, 0, n]) else 0.0
                    levels[side_name] = max(fl, leak)
            if reasons:
                sb["unresolved"] = "; ".join(reasons)
                sb["below"] = levels
            sidebands[st][k] = sb

    def floors(h, s):
        return ({f"stage{j + 1}": {str(i + 1): float(h[j, i]) for i in range(n_h)} for j in range(S)},
                {f"stage{j + 1}": {str(i + 1): {"lower": float(s[j, i, 0, 0]), "upper": float(s[j, i, 0, 1])}
                                   for i in range(n_h)} for j in range(S)})

    h_f, sb_f = floors(hf, sf) if with_floor else (None, None)
    return {
        "operating_point": operating_point,
        "mesh_frequency_hz": [float(f) for f in np.asarray(mesh_frequency_hz)],
        "shaft_frequency_hz": [float(f) for f in np.asarray(shaft_frequency_hz)],
        "sideband_shaft_hz": [float(f) for f in np.asarray(
            shaft_frequency_hz if sideband_shaft_hz is None else sideband_shaft_hz)][:S],
        "harmonics": harmonics,
        "sidebands": sidebands,
        "unresolved_harmonics": why_h,
        "noise_floor": {"harmonics": h_f, "sidebands": sb_f},
        "units": units,
    }


def mesh_report(response, op_human: dict, sideband_shafts=(0, 1)) -> dict:
    """Mesh-harmonic and sideband amplitudes in the `gearjax simulate --json` layout;
    sidebands at the shafts `sideband_shafts` (see `spectrum.mesh_lines`)."""
    from ..signal.spectrum import mesh_lines

    kw = dict(harmonics=(1, 2, 3), sidebands=(1,), sideband_shafts=sideband_shafts)
    try:
        lines, with_floor = mesh_lines(response, floor=True, **kw), True
    except ValueError as e:  # a record too short to resolve the bins beside a line
        warnings.warn(f"no noise floor: {e}", stacklevel=2)
        lines, with_floor = mesh_lines(response, floor=False, **kw), False
    fr = np.asarray(response.shaft_frequency)[list(sideband_shafts)]
    return lines_report(lines, response.mesh_frequency, response.shaft_frequency, op_human, "m/s^2", with_floor, fr)


def format_lines(rep: dict, what: str) -> str:
    """The text table of a `lines_report`: each line's amplitude of `what`, with its
    noise floor in brackets; a line that is not a value reads "< X", X the level it lies
    under (its floor, or its harmonic's leakage), and sidebands the window does not resolve
    say so."""
    out = []
    nf = rep["noise_floor"]
    for j, key in enumerate(rep["harmonics"]):
        fm = rep["mesh_frequency_hz"][j]
        out.append(f"stage {j + 1}: f_m = {fm:.2f} Hz, sidebands at +- {rep['sideband_shaft_hz'][j]:.3f} Hz   amplitudes of "
              f"{what} ({rep['units']}), noise floor in brackets")
        for i, a in rep["harmonics"][key].items():
            sb = rep["sidebands"][key][i]

            def fmt(key2, side=None, key=key, i=i):
                if nf[key2] is None:
                    return "      n/a"
                v = nf[key2][key][i]
                return f"{(v if side is None else v[side]):9.3g}"

            def val(v, level):  # a line that is not a value: the level it lies under
                return f"<{level:9.3g}" if v is None else f"{v:10.4g}"

            lv = sb.get("below", {})
            head = f"  {i}x f_m: {val(a, nf['harmonics'][key][i] if a is None else 0)} [{fmt('harmonics')}]"
            if sb.get("unresolved", "").startswith("unresolved: the sidebands lie"):  # the window
                out.append(f"{head}   sidebands {sb['unresolved']}")
                continue
            out.append(f"{head}   lower sideband {val(sb['lower'], lv.get('lower'))} [{fmt('sidebands', 'lower')}]   "
                       f"upper sideband {val(sb['upper'], lv.get('upper'))} [{fmt('sidebands', 'upper')}]")
        if any(sb.get("below") for sb in rep["sidebands"][key].values()) or rep.get("unresolved_harmonics", {}).get(key):
            out.append("  (< X: the line lies below X, its noise floor or its harmonic's window leakage, and is not "
                       "a value)")
    return "\n".join(out)


def calibration_report(problem, res) -> dict:
    """The `gearjax calibrate --json` layout: fitted values, standard errors, whether each is
    determined, the correlation matrix and one row per target (measured, fitted, residual)."""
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
                           "description": parameters.get(n).description, "unit": parameters.get(n).unit} for n in res.names},
        "correlation": np.asarray(res.correlation).tolist(),
        "loss": res.loss, "iterations": res.iterations, "history": res.history, "starts": res.starts,
        "identifiable": res.identifiable, "message": res.message, "targets": rows,
    }


def modes_report(gearbox, op) -> dict:
    """`gearjax modes --json` layout: every mode with its frequency, damping and dominant DOFs."""
    md = modes(linearize(gearbox, op))
    return {"modes": [{"frequency_hz": float(md.frequency_hz[k]), "damping_ratio": float(md.damping_ratio[k]),
                       "dominant_dofs": [{"dof": n, "energy_fraction": e} for n, e in md.dominant(k)]}
                      for k in range(len(md.frequency_hz))]}
