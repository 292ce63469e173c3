"""Figures of the reports (`gearjax.workflows.reports`) and sweeps, saved as PNG (needs
matplotlib: `pip install 'gearjax[plot]'`)."""

from __future__ import annotations

import numpy as np


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ValueError("plots need matplotlib: pip install 'gearjax[plot]'") from None
    return plt


def plot_lines(path, spectrum, rep: dict, title: str):
    """Save the amplitude spectrum with the mesh harmonics and sidebands marked."""
    plt = _pyplot()
    f, amp = spectrum
    n_h = len(next(iter(rep["harmonics"].values())))
    fmax = (n_h + 0.5) * max(rep["mesh_frequency_hz"])
    keep = (f > 0) & (f <= fmax)
    fig, ax = plt.subplots(figsize=(10, 4.5), constrained_layout=True)
    ax.semilogy(f[keep], amp[keep], lw=0.6, color="0.35", label="amplitude spectrum")
    colours = ("tab:red", "tab:blue")
    nf = rep["noise_floor"]
    below = {"label": "below its noise floor (drawn at the floor)"}

    def mark_floor(f, level):  # a line the analysis cannot tell from noise: its floor, not a value
        ax.plot(f, level, "x", color="0.5", ms=5, **below)
        below.pop("label", None)

    for j, key in enumerate(rep["harmonics"]):
        fm = rep["mesh_frequency_hz"][j]
        fr = rep.get("sideband_shaft_hz", rep["shaft_frequency_hz"])[j]
        for i, a in rep["harmonics"][key].items():
            fi = int(i) * fm
            if a is None:
                mark_floor(fi, nf["harmonics"][key][i])
            else:
                ax.plot(fi, a, "v", color=colours[j % 2], ms=7, label=f"stage {j + 1}: i f_m" if i == "1" else None)
            sb = rep["sidebands"][key][i]
            if sb.get("unresolved", "").startswith("unresolved: the sidebands lie"):  # the window: nothing to mark
                continue
            for side, f in (("lower", fi - fr), ("upper", fi + fr)):
                if sb[side] is None:
                    mark_floor(f, nf["sidebands"][key][i][side])
                else:
                    ax.plot(f, sb[side], "o", mfc="none", color=colours[j % 2], ms=5,
                            label=f"stage {j + 1}: i f_m +- f_r" if (i, side) == ("1", "lower") else None)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"amplitude ({rep['units']})")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_calibration(path, rep: dict):
    """Measured against fitted amplitude of every target, one panel per operating point."""
    plt = _pyplot()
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


def plot_sweep(path, ds, x: str | None = None, source: str = "sweep"):
    """Harmonic and first-sideband amplitudes of a grid sweep (`gearjax.workflows.sweep`'s Dataset
    `ds`) against the swept parameter `x` (default the first), one curve per value of the
    others. **Raises** `ValueError` for a point-list sweep or an `x` that was not swept."""
    plt = _pyplot()
    swept = ds.attrs.get("swept", "").split()
    if not swept or "point" in ds.dims:
        raise ValueError(f"{source}: a sweep plot draws grid sweeps (parameters as dimensions)")
    x = x or swept[0]
    if x not in swept:
        raise ValueError(f"x = {x!r} is not a swept parameter of {source} ({swept})")
    others = [n for n in swept if n != x]
    h = ds.harmonic_amplitude.stack(curve=others) if others else ds.harmonic_amplitude.expand_dims(curve=[0])
    sb = ds.sideband_amplitude.isel(order=0).mean("side")
    sb = sb.stack(curve=others) if others else sb.expand_dims(curve=[0])
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    xs = ds[x].values
    unit = ds[x].attrs.get("units", "-")
    for j, stage in enumerate(ds.stage.values):
        for c in range(h.sizes["curve"]):
            lab = "" if not others else ", ".join(f"{n}={v}" if isinstance(v, str) else f"{n}={v:g}"
                                                  for n, v in zip(others, np.atleast_1d(h.curve.values[c])))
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
    fig.suptitle(f"{source}: line amplitudes against {x}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
