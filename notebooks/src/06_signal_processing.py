# %% [markdown]
# # 06 TSA and modulation signal bispectrum on the PHM 2009 helical recordings
#
# The condition-monitoring chain of thesis Chapter 3, applied to real recordings of the PHM
# 2009 helical test gearbox (input 16T/48T, idler 24T/40T; `../shared/data/phm09-helical/`):
# the healthy box against one with a chipped tooth on the 24T pinion of the idler shaft, both
# at 40 Hz input and high load. Time synchronous averaging over revolutions of the idler
# shaft (tachometer on the input, 10 pulses per revolution, resampled to the idler angle at
# 16/48 of it) shows the chipped tooth once per revolution; the modulation signal
# bispectrum (MSB) sliced at the stage-2 mesh frequency over the idler-shaft orders (the
# view of thesis Chapters 7-8) separates the fault's modulation from noise. Signals in volts
# of the output-plate accelerometer (10 mV/g). The notebook skips the data part when the
# folder is absent.

# %%
import jax

jax.config.update("jax_enable_x64", True)  # float64 is required (importing gearjax also sets it)
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import gearjax as gj

DATA = Path("..").resolve().parent / "shared" / "data" / "phm09-helical"
FILES = {"healthy": "helical_1_40hz_High_1.zip", "chipped 24T pinion": "helical_2_40hz_High_1.zip"}
HAVE_DATA = all((DATA / f).exists() for f in FILES.values())
print("recordings found" if HAVE_DATA else f"no recordings at {DATA}: the cells below skip")

# %%
recs = {}
if HAVE_DATA:
    for k, f in FILES.items():
        recs[k] = gj.load_recording(DATA / f, fs=66666.67, tach_channel=2, ppr=10, channels=[1])
        print(f"{k}: {recs[k].data.shape[1]} samples, input shaft {recs[k].shaft_speed():.2f} Hz")

# %% [markdown]
# ## Time synchronous average over the idler shaft
#
# The idler turns at 16/48 of the input. Averaging over its revolutions keeps what is
# synchronous with it (its own 24T mesh with the 40T gear at order 24, and the 48T gear's mesh
# at order 16) and averages out the rest by sqrt(number of revolutions).

# %%
if HAVE_DATA:
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    avg = {}
    for ax, (k, rec) in zip(axes, recs.items()):
        angle, a, b = rec.shaft_angle(16 / 48)
        sy = gj.tsa(rec.channel(0)[a:b], angle)
        avg[k] = np.asarray(sy.average)
        deg = np.arange(avg[k].size) * 360.0 / avg[k].size
        ax.plot(deg, avg[k], lw=0.7)
        ax.set_title(f"{k}: TSA over {sy.resampled.shape[0]} idler revolutions, RMS {np.std(avg[k]) * 1e3:.2f} mV, "
                     f"kurtosis {float(gj.kurtosis(avg[k])):.2f}")
        ax.set_ylabel("V")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("idler-shaft angle (deg)")
    fig.tight_layout()

# %% [markdown]
# ## Order spectra of the averages
#
# Orders of the idler shaft: the stage-2 mesh (24T) at 24 and its harmonics, the stage-1 mesh
# (48T gear on the idler) at 48; a fault on the 24T pinion adds sidebands at 24 +- k.

# %%
if HAVE_DATA:
    fig, ax = plt.subplots(figsize=(11, 4))
    for k, x in avg.items():
        A = np.abs(np.fft.rfft(x * np.hanning(x.size))) * 2 / np.hanning(x.size).sum()
        ax.semilogy(np.arange(A.size), A, lw=0.8, label=k)
    for o in (24, 48, 72):
        ax.axvline(o, color="0.7", lw=0.8, zorder=0)
    ax.set_xlim(0, 90)
    ax.set_xlabel("order of the idler shaft")
    ax.set_ylabel("amplitude (V)")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()

# %% [markdown]
# ## MSB slices at the stage-2 mesh frequency (thesis Chapters 7-8)
#
# `msb_slice` evaluates the MSB `E[X(f_c + f) X(f_c - f) X*(f_c) X*(f_c)]` and its
# coherence at the exact carrier `f_c = f_m2` and modulation frequencies `f = k f_idler`,
# k = 1..6, over Hann segments of 2^14 samples (4.1 Hz resolution, 70 % overlap). A
# coherence near 1 means the sidebands are phase-locked to the carrier: modulation, not
# noise.

# %%
if HAVE_DATA:
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    ks = np.arange(1, 7)
    for k, rec in recs.items():
        f_in = rec.shaft_speed()
        f_idler, f_m2 = f_in * 16 / 48, 24 * f_in * 16 / 48
        B, b2 = gj.msb_slice(rec.channel(0), rec.fs, f_m2, ks * f_idler, nperseg=2**14)
        axes[0].semilogy(ks, np.abs(np.asarray(B)), "o-", label=k)
        axes[1].plot(ks, np.asarray(b2), "o-", label=k)
        print(f"{k}: |B| " + ", ".join(f"{v:.2e}" for v in np.abs(np.asarray(B))) + " V^4\n    coherence "
              + ", ".join(f"{v:.3f}" for v in np.asarray(b2)))
    axes[0].set_ylabel("|MSB| (V^4)")
    axes[1].set_ylabel("MSB coherence")
    axes[1].set_ylim(0, 1)
    for ax in axes:
        ax.set_xlabel("modulation order k (f = k f_idler) at carrier f_m2")
        ax.grid(alpha=0.3, which="both")
        ax.legend()
    fig.tight_layout()

# %% [markdown]
# What the recordings show: the TSA of the chipped box has a burst near 285 deg of the
# idler revolution and its kurtosis rises from 2.9 to 4.4, the signature of a local tooth
# fault. The MSB slice at f_m2 does not rise: the chipped box's stage-2 carrier is 3.8
# times weaker (0.76 against 2.87 mV at order 8 of the input; `gearjax spectrum`), and the
# MSB scales with the carrier squared; its coherence over the idler orders is also lower
# (0.07-0.31 against 0.25-0.77). Between these two records this one slice does not point
# to the fault; the thesis's MSB detections compared one gearbox before and after a seeded
# fault, and looked at several carriers.
