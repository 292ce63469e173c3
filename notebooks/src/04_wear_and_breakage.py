# %% [markdown]
# # 04 Wear and tooth breakage: trends of the mesh harmonics and sidebands
#
# Sweeps of the thesis gearbox with `gj.sweep` (one vmapped, compiled batch per sweep):
# uniform wear of the stage-1 pinion from 0 to 10 % of the active path L_CD (thesis Figs
# 6-11 to 6-16), a broken stage-1 pinion tooth at 0, 20 and 40 % severity (Figs 5-26 to
# 5-31), and the wear trend for other face widths and helix angles of stage 1 (Figs 6-17,
# 6-18). Each point runs 0.1 s of settling and 0.3 s of analysis at dt = 5 us (the CLI uses
# 0.3 s + 1 s; these shorter runs keep the notebook to a few minutes and move the harmonics
# by well under 1 %, benchmarks/README.md). Amplitudes in m/s^2 of the sensor signal.

# %%
import jax

jax.config.update("jax_enable_x64", True)  # float64 is required (importing gearjax also sets it)
import tomllib

import matplotlib.pyplot as plt
import numpy as np

import gearjax as gj
from gearjax.files.gearbox_file import default_gearbox_path, gearbox_from_dict
from gearjax.model.simulate import Settings

gb, op = gj.load_gearbox()
S = Settings(settle=0.1, duration=0.3)

# %% [markdown]
# ## Uniform wear of the stage-1 pinion (Figs 6-11 to 6-16)

# %%
wear = gj.sweep(gb, op, grid={"wear_ratio_1": np.linspace(0.0, 0.10, 11)}, settings=S, progress=False)
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
for i in (1, 2, 3):
    axes[0].plot(wear.wear_ratio_1 * 100, wear.harmonic_amplitude.sel(stage=1, harmonic=i), "o-", label=f"{i}x f_m1")
    sb = wear.sideband_amplitude.sel(stage=1, harmonic=i, order=1)
    axes[1].plot(wear.wear_ratio_1 * 100, sb.sel(side="lower"), "v-", label=f"{i}x f_m1 - f_r1")
    axes[1].plot(wear.wear_ratio_1 * 100, sb.sel(side="upper"), "^--", label=f"{i}x f_m1 + f_r1")
axes[0].set_ylabel("harmonic amplitude (m/s^2)")
axes[1].set_ylabel("sideband amplitude (m/s^2)")
axes[1].set_yscale("log")
for ax in axes:
    ax.set_xlabel("stage-1 pinion wear (% of L_CD)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.tight_layout()
print("status of every point:", wear.status.values.tolist())

# %% [markdown]
# The third harmonic rises with wear and the second falls: the h-th harmonic of the mesh
# stiffness goes as `|sinc(h (1 - r) eps_a)|` (notebook 01), and for eps_a = 1.669 the
# second harmonic's sinc falls as the active path shortens while the third's rises. The
# thesis reports the second harmonic rising; our reading is in the README's model notes.
# Uniform wear is the same on every tooth, so the shaft-order sidebands stay at the level
# of the window's leakage: wear alone does not modulate.

# %% [markdown]
# ## A broken tooth on the stage-1 pinion (Figs 5-26 to 5-31)
#
# A rectangular break (the end of one tooth over its full height, `severity` of its
# length) comes into mesh once per pinion revolution, so it modulates the mesh at f_r1 and
# raises the sidebands.

# %%
brk = gj.sweep(gb, op, grid={"breakage_severity_1": [0.0, 0.2, 0.4]}, settings=S, progress=False)
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
x = np.arange(3)
for k, sev in enumerate(brk.breakage_severity_1.values):
    h = brk.harmonic_amplitude.sel(breakage_severity_1=sev, stage=1)
    sb = brk.sideband_amplitude.sel(breakage_severity_1=sev, stage=1, order=1).mean("side")
    axes[0].bar(x + (k - 1) * 0.27, h, width=0.27, label=f"{sev:.0%} breakage")
    axes[1].bar(x + (k - 1) * 0.27, sb, width=0.27, label=f"{sev:.0%} breakage")
for ax, lab in ((axes[0], "harmonic"), (axes[1], "mean first sideband")):
    ax.set_xticks(x, [f"{i}x f_m1" for i in (1, 2, 3)])
    ax.set_ylabel(f"{lab} amplitude (m/s^2)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend()
axes[1].set_yscale("log")
fig.tight_layout()
ratio = (brk.sideband_amplitude.sel(stage=1, order=1).mean("side") / brk.sideband_amplitude.sel(
    stage=1, order=1, breakage_severity_1=0.0).mean("side"))
print("stage-1 sidebands relative to the healthy gearbox:\n", ratio.round(1).to_pandas() if hasattr(ratio, "to_pandas")
      else ratio.values)

# %% [markdown]
# ## Face width and helix angle of stage 1 (Figs 6-17, 6-18)
#
# Each variant is a new gearbox built from the default file with one value changed (its
# ISO stiffness density, contact and overlap ratios and the number of pairs follow), then a
# wear sweep of 0, 5 and 10 %.

# %%
base = tomllib.loads(default_gearbox_path().read_text())
variants = {"face width 20 mm": ("face_width_mm", 20.0), "face width 25 mm (thesis)": ("face_width_mm", 25.0),
            "face width 30 mm": ("face_width_mm", 30.0), "helix 20 deg": ("helix_angle_deg", 20.0),
            "helix 34 deg": ("helix_angle_deg", 34.0)}
fig, axes = plt.subplots(1, 3, figsize=(14, 4))
for name, (key, val) in variants.items():
    d = tomllib.loads(default_gearbox_path().read_text())
    d["stage"][0][key] = val
    g, o = gearbox_from_dict(d, name)
    ds = gj.sweep(g, o, grid={"wear_ratio_1": [0.0, 0.05, 0.10]}, settings=S, progress=False)
    st = g.stages[0].geometry()
    for i, ax in zip((1, 2, 3), axes):
        ax.plot(ds.wear_ratio_1 * 100, ds.harmonic_amplitude.sel(stage=1, harmonic=i), "o-",
                label=f"{name} (eps_a {float(st.eps_a):.2f}, eps_b {float(st.eps_b):.2f})")
for i, ax in zip((1, 2, 3), axes):
    ax.set_title(f"{i}x f_m1")
    ax.set_xlabel("stage-1 pinion wear (% of L_CD)")
    ax.set_ylabel("amplitude (m/s^2)")
    ax.grid(alpha=0.3)
axes[0].legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# The fundamental follows the overlap ratio: the stiffness harmonic goes as
# `|sinc(h eps_b)|` (notebook 01), and the thesis's eps_b = 2.89 sits near 3, where the
# helical overlap almost cancels the first harmonic. A 20 mm face (eps_b 2.31) has 3.9
# times the 1x amplitude of the 25 mm thesis face, and the wear trends of 2x and 3x change
# sign between the variants, so no one wear trend holds for every helical gearbox.
