# %% [markdown]
# # 05 Calibration: which parameters do mesh-harmonic amplitudes determine?
#
# Gradient-based calibration with `gearjax.workflows.calibrate`: first a design check with
# `information` (the Gauss-Newton standard errors at a guess, before any fit) that shows the
# mesh damping is only observable when a harmonic sits on a mesh resonance; then a
# synthetic recovery (targets made by the model at known parameters with 3 % noise, fitted
# from the default start by Levenberg-Marquardt on `jax.jacfwd`); then the PHM 2009 helical
# recordings (`../shared/data/phm09-helical/`, skipped when absent), measured against
# fitted amplitudes from `calibration/phm09_helical.py`. Amplitudes in m/s^2 (model) and V
# (recordings), residuals in dB.

# %%
import jax

jax.config.update("jax_enable_x64", True)  # float64 is required (importing gearjax also sets it)
import dataclasses
import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import gearjax as gj
from gearjax.files.targets import targets_from_rows
from gearjax.workflows.calibrate import Problem, fit, information

gb, op = gj.load_gearbox()
K1 = "stiffness_density_n_per_mm_um_1"  # N/(mm um)
TRUTH = {"mesh_damping_ratio": 0.065, K1: 1.06 * gj.parameters.get(K1).value(gb, op), "wear_ratio_1": 0.03}
SIG = 20 * np.log10(1.03)  # 3 % multiplicative noise, in dB


def table(speeds):
    rows = [{"speed_rpm": sp, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": st, "harmonic": h, "sideband": 0,
             "amplitude": 1.0, "uncertainty_db": SIG} for sp in speeds for st in (1, 2) for h in (1, 2, 3)]
    return targets_from_rows(rows, "synthetic")


# %% [markdown]
# ## Design check: can these targets determine the damping?
#
# At 1485 and 1200 rpm the 1x-3x lines sit below the stage-1 mesh mode (10.5 kHz, `gj.modes`)
# and hardly depend on the damping. At 3590 rpm, 3x f_m1 falls on that mode.

# %%
for speeds in ((1485.0, 1200.0), (1485.0, 3590.0)):
    p = Problem(gb, table(speeds), tuple(TRUTH))
    info = information(p, p.theta_of(TRUTH))
    print(f"speeds {speeds} rpm:")
    for n in p.names:
        print(f"   {n:34s} standard error {info.std_errors[n]:.3g} (truth {TRUTH[n]:.4g}), "
              f"{'determined' if info.determined[n] else 'NOT determined'}")

# %% [markdown]
# ## Synthetic recovery
#
# Targets at 1485 and 3590 rpm from the model at the truth, times 3 % log-normal noise; the
# fit starts from the gearbox file (damping 0.05, ISO stiffness, wear 1 %) and first fits
# stiffness and wear with the damping held (`hold_first`), then all three.

# %%
t0 = table((1485.0, 3590.0))
p = Problem(gb, t0, tuple(TRUTH))
a_true = np.asarray(jax.jit(p.amplitudes)(p.theta_of(TRUTH))[0])
noise = np.exp(np.random.default_rng(1).normal(0.0, np.log(1.03), a_true.size))
p = Problem(gb, dataclasses.replace(t0, amplitude=a_true * noise), tuple(TRUTH))
res = fit(p, progress=False)
print(res.message)
for n in res.names:
    print(f"{n:34s} fitted {res.values[n]:.5g} +- {res.std_errors[n]:.2g}   truth {TRUTH[n]:.4g}")
print("correlation matrix:\n", np.round(res.correlation, 2))

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
lab = [f"{int(t0.operating_points[t0.op_index[k]][0])} rpm {t0.stage[k]}:{t0.harmonic[k]}x" for k in range(len(t0))]
x = np.arange(len(t0))
axes[0].semilogy(x, p.targets.amplitude, "ko", label="targets (truth x noise)")
axes[0].semilogy(x, res.amplitudes, "r_", ms=14, mew=2, label="fitted model")
axes[0].set_xticks(x, lab, rotation=90, fontsize=7)
axes[0].set_ylabel("amplitude (m/s^2)")
axes[0].legend()
axes[1].semilogy(np.arange(1, len(res.history) + 1), res.history, "o-")
axes[1].set_xlabel("iteration (held-damping stage, then all)")
axes[1].set_ylabel("loss (sum of squared weighted dB residuals / 2)")
for ax in axes:
    ax.grid(alpha=0.3, which="both")
fig.tight_layout()

# %% [markdown]
# ## The PHM 2009 helical gearbox
#
# `calibration/phm09_helical.py` fits an assumed-dimension model
# (`calibration/configs/phm09_helical.toml`) jointly to the six healthy recordings (three
# speeds, two load classes, both accelerometers) with a transfer path per channel and a
# torque per load class (docs "Calibration on a test rig"); the unpublished helix angle is
# fitted too, from the best point of a 10-value start grid across the gearbox file's range
# (its loss has several minima). It predicts each speed from the other two, and fits the
# fault severities relative to the healthy fit. Rerun it to refresh
# the stored results read here; one line is measured again from its recording to show the
# stored targets are the recordings' lines.

# %%
DATA = Path("..").resolve().parent / "shared" / "data" / "phm09-helical"
RESULTS = Path("..").resolve() / "calibration" / "results" / "phm09_helical.json"
if DATA.exists() and RESULTS.exists():
    from gearjax.files.recording import spectrum_analysis

    stored = json.loads(RESULTS.read_text())
    rows = stored["healthy"]["targets"]
    rec = gj.load_recording(DATA / "helical_1_40hz_High_1.zip", fs=66666.67, tach_channel=2, ppr=10, channels=[1])
    lines = spectrum_analysis(rec, 0, (16, 24), (1.0, 16 / 48), 3)[0]
    first = next(r for r in rows if r["file"] == "helical_1_40hz_High_1.zip" and r["channel"] == "output_plate"
                 and r["stage"] == 1 and r["harmonic"] == 1 and r["sideband"] == 0)
    print(f"40 Hz High, output plate, 1x f_m1: measured now {float(lines.harmonics[0, 0]):.6g} V, "
          f"stored target {first['measured']:.6g} V")
    fig, axes = plt.subplots(1, 4, figsize=(19, 4.2))
    for ax, ch in zip(axes[:2], ("input_plate", "output_plate")):
        rr = [r for r in rows if r["channel"] == ch and not r["upper_bound"]]
        m = np.array([r["measured"] for r in rr])
        fv = np.array([r["fitted"] for r in rr])
        sb = np.array([r["sideband"] != 0 for r in rr])
        ax.loglog(m[~sb], fv[~sb], "o", label="harmonics")
        ax.loglog(m[sb], fv[sb], ".", label="+-1 sidebands")
        lim = np.array([m.min() / 2, m.max() * 2])
        ax.plot(lim, lim, "k-", lw=1)
        ax.fill_between(lim, lim / 2, lim * 2, color="0.85", label="+-6 dB")
        ax.set_xlabel("measured (V)")
        ax.set_ylabel("fitted (V)")
        ax.set_title(f"healthy joint fit, {ch}")
        ax.legend(fontsize=7)
    hs = stored["holdout"]
    xx = np.arange(len(hs))
    axes[2].bar(xx - 0.2, [h["rms_db"] for h in hs.values()], 0.4, label="model prediction")
    axes[2].bar(xx + 0.2, [h["naive_rms_db"] for h in hs.values()], 0.4, label="naive (nearest speed)")
    axes[2].set_xticks(xx, [f"{s} Hz held out" for s in hs])
    axes[2].set_ylabel("RMS error of the held-out lines (dB)")
    axes[2].legend(fontsize=7)
    grid = stored["healthy"].get("start_grid")
    if grid is not None:
        v = np.array(grid["values"])[:, 0]
        axes[3].plot(v, grid["loss"], "o-", label="start grid")
        fitted = stored["healthy"]["parameters"]["helix_angle_deg"]["value"]
        axes[3].axvline(fitted, color="tab:red", lw=1, label=f"fitted {fitted:.2f} deg")
        axes[3].set_xlabel("helix angle (deg), both stages")
        axes[3].set_ylabel("loss at the start values")
        axes[3].set_title("healthy fit: start grid")
        axes[3].legend(fontsize=7)
    fig.tight_layout()
    print(stored["healthy"]["message"])
    for s, h in hs.items():
        print(f"held out {s} Hz: prediction {h['rms_db']:.2f} dB, naive {h['naive_rms_db']:.2f} dB")
else:
    print("PHM09 recordings or stored results not found: skipped")

# %% [markdown]
# The synthetic case recovers every parameter within its standard errors. On the real
# recordings the joint fit leaves several dB per line (the results page,
# `calibration/results/phm09_helical.md`, gives the numbers and what limits them: the
# High and Low runs of one speed differ line by line by far more than any one load factor
# can follow; `calibration/results/phm09_limits.md` measures what three changes of the
# model form do against it).
