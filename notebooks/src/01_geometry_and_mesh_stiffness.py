# %% [markdown]
# # 01 Geometry and mesh stiffness of the thesis gearbox
#
# What the contact-line model gives for the two helical stages of the thesis gearbox
# (Brethee 2017, Table 5-1): the length of the contact line of each tooth pair and their sum
# against the pinion rotation (thesis Fig 5-6), the time-varying mesh stiffness
# `K_t = k_l L_sum` over a mesh cycle and a revolution (Figs 5-7, 5-8), how uniform wear of
# the pinion changes it (Fig 6-3), and the stiffness density `k_l` from ISO 6336-1 against the
# potential-energy method. Units: mm for lengths on the plots, N/(mm um) for stiffness
# density, N/um for mesh stiffness. Public API only.

# %%
import jax

jax.config.update("jax_enable_x64", True)  # float64: gearjax requires it (importing gearjax also sets it)
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

import gearjax as gj
from gearjax.model.stiffness import iso6336_stiffness, potential_energy_stiffness_density

gb, op = gj.load_gearbox()
for j, st in enumerate(gb.stages):
    g = st.geometry()
    print(f"stage {j + 1}: z = {st.z_p}/{st.z_g}, contact ratio eps_a = {float(g.eps_a):.3f}, "
          f"overlap ratio eps_b = {float(g.eps_b):.3f}, base pitch {float(g.p_bt) * 1e3:.3f} mm, "
          f"L_CD = {float(g.L_CD) * 1e3:.3f} mm, pairs tracked {st.n_pairs}")

# %% [markdown]
# ## Contact-line length of each pair (Fig 5-6)
#
# The pinion angle enters through the roll distance `s = r_bp theta_p`; pair i sits at
# `DL_i = mod(s + (i-1) p_bt, n p_bt)`. Two mesh cycles are drawn.

# %%
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
for j, (st, ax) in enumerate(zip(gb.stages, axes)):
    g = st.geometry()
    s = jnp.linspace(0.0, 2 * g.p_bt, 800)
    L = jax.vmap(lambda si: gj.contact_line_lengths(gj.pair_positions(si, g.p_bt, st.n_pairs), g, 0.0, st.spur,
                                                    st.b))(s)
    theta_deg = np.degrees(np.asarray(s / g.r_bp))
    for i in range(st.n_pairs):
        ax.plot(theta_deg, np.asarray(L[:, i]) * 1e3, lw=1, label=f"pair {i + 1}")
    ax.plot(theta_deg, np.asarray(L.sum(axis=1)) * 1e3, "k", lw=2, label="sum L_sum")
    ax.set_xlabel("pinion rotation (deg)")
    ax.set_ylabel("contact-line length (mm)")
    ax.set_title(f"stage {j + 1} ({st.z_p}/{st.z_g} teeth)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# ## Mesh stiffness over a revolution (Figs 5-7, 5-8) and with wear (Fig 6-3)
#
# `mesh_stiffness_curve` samples `K_t` at the nominal rotation. Uniform pinion wear of ratio
# `r = delta / L_CD` removes the first `delta` of the active path: the double-contact zones
# shrink and the mean stiffness falls.

# %%
fig, axes = plt.subplots(2, 2, figsize=(12, 7))
for j, st in enumerate(gb.stages):
    x, _, K = gj.mesh_stiffness_curve(st, n_per_mesh=64, revolutions=1.0)
    axes[0, j].plot(np.asarray(x), np.asarray(K) / 1e6, lw=0.8)
    axes[0, j].set_xlabel("mesh periods (one pinion revolution)")
    axes[0, j].set_ylabel("K_t (N/um)")
    axes[0, j].set_title(f"stage {j + 1}: mesh stiffness over a revolution")
    for r in (0.0, 0.05, 0.10):
        worn = gj.with_wear(gb, r, j + 1).stages[j]
        x, _, K = gj.mesh_stiffness_curve(worn, n_per_mesh=128, revolutions=2.0 / worn.z_p)
        axes[1, j].plot(np.asarray(x), np.asarray(K) / 1e6, label=f"wear {r:.0%} of L_CD, mean {float(K.mean()) / 1e6:.0f}")
    axes[1, j].set_xlabel("mesh periods")
    axes[1, j].set_ylabel("K_t (N/um)")
    axes[1, j].set_title(f"stage {j + 1}: two mesh cycles, with pinion wear")
    axes[1, j].legend(fontsize=8)
for ax in axes.ravel():
    ax.grid(alpha=0.3)
fig.tight_layout()

# %% [markdown]
# Which mesh harmonics wear raises and which it lowers follows from the shape of `L_sum`:
# the h-th harmonic of the stiffness is `2 |sinc(h (1 - r) eps_a) sinc(h eps_b)|` of its mean
# (`gj.stiffness_harmonic`, checked against the sampled curve in the tests).

# %%
from gearjax.model.faults import stiffness_harmonic

r = np.linspace(0.0, 0.10, 21)
fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
for j, st in enumerate(gb.stages):
    for h in (1, 2, 3):
        axes[j].plot(r * 100, [float(stiffness_harmonic(st, h, ri)) for ri in r], label=f"{h}x f_m")
    axes[j].set_xlabel("pinion wear (% of L_CD)")
    axes[j].set_ylabel("harmonic / mean stiffness")
    axes[j].set_title(f"stage {j + 1}: stiffness harmonics against wear")
    axes[j].grid(alpha=0.3)
    axes[j].legend()
fig.tight_layout()

# %% [markdown]
# ## Stiffness density: ISO 6336-1 against the potential-energy method
#
# The model uses `k_l = c_gamma_alpha cos(beta_b) / eps_a` from ISO 6336-1 (method B) unless
# the gearbox file gives a value. The potential-energy (slice) method with the Sainsot
# fillet-foundation term is an independent estimate, useful as a calibration prior.

# %%
for j, st in enumerate(gb.stages):
    iso = iso6336_stiffness(st)
    k_pe, k_path = potential_energy_stiffness_density(st)
    print(f"stage {j + 1}: ISO 6336 k_l = {float(iso['k_l']) / 1e9:.2f} N/(mm um) "
          f"(c_gamma_alpha {float(iso['c_gamma_alpha']) / 1e9:.2f}), potential energy k_l = {float(k_pe) / 1e9:.2f} "
          f"N/(mm um), ratio {float(k_pe / iso['k_l']):.2f}; model uses {float(st.stiffness_density) / 1e9:.2f}")
