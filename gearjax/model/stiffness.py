"""Mesh stiffness, mesh damping and two estimators of the stiffness density k_l
(docs/model/stiffness.md; thesis 5.4, Eq 5.33-5.34; ISO 6336-1:2019 clause 9;
Tian 2004; Wu, Zuo & Parey 2008; Sainsot, Velex & Duverger 2004).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .. import _validation as V
from .geometry import array_namespace, involute, stage_geometry

N_PER_MM_UM = 1e9  # 1 N/(mm um) = 1e9 N/m^2


class AbstractMeshStiffness(eqx.Module):
    """How the transverse mesh stiffness K_t (N/m) follows the contact lines, and the
    contact law: `contact_loss` (static) True when a tooth pair whose own deflection turns
    negative carries no force (stiffness and damping), with the law smoothed over
    +-`contact_smoothing` (m; `errors.smooth_ramp`); False: a bilateral, linear mesh."""

    def stiffness(self, k_l, l_sum, l_mean):  # pragma: no cover - abstract
        raise NotImplementedError


class ContactLineStiffness(AbstractMeshStiffness):
    """`K_t(t) = k_l L_sum(t)` (thesis Eq 5.33): the time-varying mesh stiffness, with
    contact loss (`AbstractMeshStiffness`) unless `contact_loss=False`. The default
    smoothing half-width, 0.05 um, is 1/90 of the smaller static mesh deflection of the
    thesis gearbox at its rated point (4.6 um, stage 1; 8.8 um stage 2; from
    `dynamics.initial_state`, docs/model/errors.md), so a loaded exact mesh stays outside
    the band and gives the linear law's numbers exactly."""

    contact_loss: bool = eqx.field(static=True, default=True)
    contact_smoothing: float = eqx.field(static=True, default=0.05e-6)  # a model choice, folded into the kernels

    def __check_init__(self):
        if V.is_concrete(self.contact_smoothing):
            V.in_range("contact_smoothing", self.contact_smoothing, 0.0, 1e-5, "m", lo_open=True)

    def stiffness(self, k_l, l_sum, l_mean):
        return k_l * l_sum


class MeanStiffness(AbstractMeshStiffness):
    """`K_t = k_l mean(L_sum)`: constant stiffness, bilateral, without manufacturing errors
    (the linear model, thesis 5.10.1: modes and the static equilibrium)."""

    contact_loss: ClassVar[bool] = False
    contact_smoothing: ClassVar[float] = 0.05e-6

    def stiffness(self, k_l, l_sum, l_mean):
        return k_l * l_mean + 0.0 * l_sum


def equivalent_mass(r_bp, r_bg, I_p, I_g):
    """Equivalent mass along the line of action `m_e = 1/(r_bp^2/I_p + r_bg^2/I_g)` (kg)
    (thesis Eq 5.34, which labels it m^4)."""
    return 1.0 / (r_bp**2 / I_p + r_bg**2 / I_g)


def mesh_damping(xi, K_t, m_e):
    """`C_t = 2 xi sqrt(K_t m_e)` (N s/m), thesis Eq 5.34."""
    return 2.0 * xi * jnp.sqrt(K_t * m_e)


# ---------------------------------------------------------------------------------------
# ISO 6336-1 single stiffness c' and mesh stiffness c_gamma_alpha


def iso6336_stiffness(stage, C_M: float = 0.8, C_R: float = 1.0, C_B: float = 1.0):
    """ISO 6336-1 (method B) stiffness of a stage, per unit face width (N/m^2).

    `q' = 0.04723 + 0.15551/z_n1 + 0.25791/z_n2 - 0.00635 x_1 - 0.11654 x_1/z_n1 - 0.00193 x_2
    - 0.24188 x_2/z_n2 + 0.00529 x_1^2 + 0.00182 x_2^2` (mm um/N), `c'_th = 1/q'`,
    `z_n = z/(cos^2(beta_b) cos(beta))`, `c' = c'_th C_M C_R C_B cos(beta)`,
    `c_gamma_alpha = c' (0.75 eps_a + 0.25)`.

    **Returns:** dict with `c_th`, `c_single`, `c_gamma_alpha` (N/m^2, i.e. N per m face
    width per m deflection) and `k_l = c_gamma_alpha cos(beta_b)/eps_a` (N/m^2 per unit
    contact-line length), which makes `k_l mean(L_sum) = c_gamma_alpha b`.
    """
    g = stage_geometry(stage)
    xp = array_namespace(g, stage.beta, stage.x_p, stage.x_g)
    cb2 = xp.cos(g.beta_b) ** 2
    zn1 = stage.z_p / (cb2 * xp.cos(stage.beta))
    zn2 = stage.z_g / (cb2 * xp.cos(stage.beta))
    x1, x2 = stage.x_p, stage.x_g
    q = (0.04723 + 0.15551 / zn1 + 0.25791 / zn2 - 0.00635 * x1 - 0.11654 * x1 / zn1
         - 0.00193 * x2 - 0.24188 * x2 / zn2 + 0.00529 * x1**2 + 0.00182 * x2**2)
    c_th = N_PER_MM_UM / q
    c_single = c_th * C_M * C_R * C_B * xp.cos(stage.beta)
    c_ga = c_single * (0.75 * g.eps_a + 0.25)
    return {"c_th": c_th, "c_single": c_single, "c_gamma_alpha": c_ga,
            "k_l": c_ga * xp.cos(g.beta_b) / g.eps_a}


# ---------------------------------------------------------------------------------------
# Potential-energy slice method with the Sainsot fillet-foundation term

_SAINSOT = {  # A, B, C, D, E, F for L*, M*, P*, Q* (Sainsot et al. 2004)
    "L": (-5.574e-5, -1.9986e-3, -2.3015e-4, 4.7702e-3, 0.0271, 6.8045),
    "M": (60.111e-5, 28.100e-3, -83.431e-4, -9.9256e-3, 0.1624, 0.9086),
    "P": (-50.952e-5, 185.50e-3, 0.0538e-4, 53.300e-3, 0.2895, 0.9236),
    "Q": (-6.2042e-5, 9.0889e-3, -4.0964e-4, 7.8297e-3, -0.1472, 0.6904),
}
_GL_X, _GL_W = np.polynomial.legendre.leggauss(48)


def _sainsot(name, h, theta):
    A, B, C, D, E, F = _SAINSOT[name]
    return A / theta**2 + B * h**2 + C * h / theta + D / theta + E * h + F


def tooth_compliance(rho, r_b, z, x, alpha_n, alpha_t, r_f, r_int, E, nu, cut_at_root: bool = True):
    """Compliance per unit face width (m^2/N... i.e. 1/(N/m^2)) of one tooth loaded at
    the involute point with radius of curvature `rho` (m): axial + bending + shear
    (Tian / Wu et al. integrals over `a` from `-alpha_1` to the root limit) + fillet
    foundation (Sainsot et al. 2004). Plane-strain slice of unit width, `L = 1`.

    The tooth half angle on the base circle is `alpha_2 = pi/(2z) + 2 x tan(alpha_n)/z +
    inv(alpha_t)` (the design notes this model was written from give it without the profile-shift
    term, i.e. for x = 0).
    When the root circle lies above the base circle the upper limit is cut at
    `alpha_r = alpha_2 - tan(acos(r_b/r_f))` (docs/model/stiffness.md) unless `cut_at_root=False`
    (then the involute is integrated down to the base circle, a longer, softer tooth).
    """
    alpha_2 = np.pi / (2 * z) + 2 * x * jnp.tan(alpha_n) / z + involute(alpha_t)
    alpha_1 = rho / r_b - alpha_2  # tan(alpha_c) = rho / r_b
    upper = jnp.where(cut_at_root & (r_f > r_b), alpha_2 - jnp.tan(jnp.arccos(jnp.minimum(r_b / r_f, 1.0))), alpha_2)
    a = 0.5 * (upper - (-alpha_1)) * _GL_X + 0.5 * (upper + (-alpha_1))
    wq = 0.5 * (upper + alpha_1) * _GL_W
    D = jnp.sin(a) + (alpha_2 - a) * jnp.cos(a)
    ca, sa = jnp.cos(alpha_1), jnp.sin(alpha_1)
    ka = jnp.sum(wq * (alpha_2 - a) * jnp.cos(a) * sa**2 / (2 * E * D))
    kb = jnp.sum(wq * 3 * (1 + ca * ((alpha_2 - a) * jnp.sin(a) - jnp.cos(a))) ** 2
                 * (alpha_2 - a) * jnp.cos(a) / (2 * E * D**3))
    ks = jnp.sum(wq * 1.2 * (1 + nu) * (alpha_2 - a) * jnp.cos(a) * ca**2 / (E * D))
    # fillet foundation, Sainsot et al. (2004)
    r_root = jnp.maximum(r_f, r_b)
    theta_f = alpha_2 - involute(jnp.arccos(jnp.minimum(r_b / r_root, 1.0)))  # half tooth angle at the root
    h = r_f / r_int
    S_f = 2 * r_f * theta_f
    u_f = r_b / ca - r_f
    kf = ca**2 / E * (_sainsot("L", h, theta_f) * (u_f / S_f) ** 2 + _sainsot("M", h, theta_f) * (u_f / S_f)
                      + _sainsot("P", h, theta_f) * (1 + _sainsot("Q", h, theta_f) * jnp.tan(alpha_1) ** 2))
    return ka + kb + ks + kf


def potential_energy_stiffness(stage, u, bore_radius_p, bore_radius_g, cut_at_root: bool = True):
    """Single-pair stiffness per unit face width (N/m^2) with the load at transverse
    position `u` (m from C): `1/k = 1/k_h + sum_(pinion, gear) (1/k_a + 1/k_b + 1/k_s + 1/k_f)`,
    Hertz `1/k_h = 4 (1 - nu^2)/(pi E)` (thesis Eq 5.14 prints it inverted)."""
    g = stage_geometry(stage)
    E, nu = stage.young_modulus, stage.poisson_ratio
    rho_p = g.L_AC + u
    rho_g = g.L_AB - g.L_AC - u
    cp = tooth_compliance(rho_p, g.r_bp, stage.z_p, stage.x_p, stage.alpha_n, g.alpha_t, g.r_fp, bore_radius_p, E, nu, cut_at_root)
    cg = tooth_compliance(rho_g, g.r_bg, stage.z_g, stage.x_g, stage.alpha_n, g.alpha_t, g.r_fg, bore_radius_g, E, nu, cut_at_root)
    ch = 4 * (1 - nu**2) / (np.pi * E)
    return 1.0 / (ch + cp + cg)


def potential_energy_stiffness_density(stage, bore_radius_p=None, bore_radius_g=None, n_points: int = 41,
                                       cut_at_root: bool = True):
    """Stiffness density k_l (N/m^2 per unit contact-line length) from the
    potential-energy method: the single-pair stiffness per unit face width averaged over
    the active path, times cos(beta_b) (a contact line of length dl covers face width
    dl cos(beta_b)). An estimate and a calibration prior, not used in the time loop.

    **Returns:** `(k_l, k_pair)` with `k_pair` the per-face-width pair stiffness at
    `n_points` positions along the path (N/m^2).
    """
    g = stage_geometry(stage)
    rp = stage.bore_radius_p if bore_radius_p is None else bore_radius_p
    rg = stage.bore_radius_g if bore_radius_g is None else bore_radius_g
    u = jnp.linspace(0.0, g.L_CD, n_points)
    k = eqx.filter_vmap(lambda uu: potential_energy_stiffness(stage, uu, rp, rg, cut_at_root))(u)
    return jnp.mean(k) * jnp.cos(g.beta_b), k
