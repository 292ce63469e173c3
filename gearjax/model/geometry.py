"""Involute helical gear geometry of one stage (docs/model/geometry.md; thesis 5.3, Table 5-1).

All lengths in metres, angles in radians. Functions are pure JAX and differentiable with
respect to every float parameter of the stage; tooth numbers are static integers. Given
concrete values (no tracer among them, as when a gearbox is built or loaded) they compute
with NumPy instead, the same formulas: eagerly, each JAX operation would be compiled (or
read from the compilation cache) on its own, some 30 programs per loaded gearbox.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import check, is_concrete

Scalar = Float[Array, ""]


class StageGeometry(NamedTuple):
    """Derived geometry of one stage. Lengths in m, angles in rad.

    A, B are the tangent points of the line of action on the pinion / gear base
    circles, C the start of active contact, P the pitch point, D the end of contact.
    """

    alpha_t: Scalar  # transverse pressure angle
    alpha_wt: Scalar  # working transverse pressure angle (with profile shift)
    beta_b: Scalar  # base helix angle
    r_p: Scalar  # reference radius, pinion
    r_g: Scalar  # reference radius, gear
    r_bp: Scalar  # base radius, pinion
    r_bg: Scalar  # base radius, gear
    r_ap: Scalar  # tip radius, pinion
    r_ag: Scalar  # tip radius, gear
    r_fp: Scalar  # root radius, pinion
    r_fg: Scalar  # root radius, gear
    a_w: Scalar  # working centre distance
    p_bt: Scalar  # transverse base pitch
    L_AB: Scalar
    L_AC: Scalar
    L_AP: Scalar
    L_CP: Scalar
    L_PD: Scalar
    L_CD: Scalar  # length of the active line of action
    B: Scalar  # b tan(beta_b): transverse extent of one contact line
    eps_a: Scalar  # transverse contact ratio
    eps_b: Scalar  # overlap ratio
    eps_g: Scalar  # total contact ratio


def array_namespace(*xs):
    """NumPy when every value in `xs` is concrete (no JAX tracer among their leaves), else
    `jax.numpy`: the functions of this module compute a built gearbox's geometry without
    compiling a program per operation, and stay traceable and differentiable."""
    return np if is_concrete(*xs) else jnp


def involute(a):
    """inv(a) = tan(a) - a."""
    return array_namespace(a).tan(a) - a


def inverse_involute(value, guess, iterations: int = 12):
    """Solve inv(a) = value by Newton's method from `guess` (fixed iteration count, differentiable)."""
    xp = array_namespace(value, guess)
    a = guess
    for _ in range(iterations):
        # d inv / da = tan^2(a)
        a = a - (involute(a) - value) / xp.tan(a) ** 2
    return a


def stage_geometry(stage) -> StageGeometry:
    """Compute the geometry of a `GearStage` (docs/model/geometry.md).

    `alpha_t = atan(tan(alpha_n)/cos(beta))`, `r = z m_n/(2 cos beta)`, `r_b = r cos(alpha_t)`,
    `beta_b = asin(sin(beta) cos(alpha_n))`, working pressure angle from the involute
    function with profile shift, `L_CD = sqrt(r_ap^2 - r_bp^2) + sqrt(r_ag^2 - r_bg^2) - a_w sin(alpha_wt)`
    (corrects thesis Eq 5.29, which is only right without profile shift),
    `eps_a = L_CD/p_bt`, `eps_b = b sin(beta)/(pi m_n)`.
    """
    zp, zg = stage.z_p, stage.z_g
    xp = array_namespace(stage.m_n, stage.alpha_n, stage.beta, stage.b, stage.x_p, stage.x_g, stage.h_a,
                         stage.r_a_p, stage.r_a_g, stage.tool_addendum)
    mn, an, beta, b = stage.m_n, stage.alpha_n, stage.beta, stage.b
    alpha_t = xp.arctan(xp.tan(an) / xp.cos(beta))
    r_p = zp * mn / (2.0 * xp.cos(beta))
    r_g = zg * mn / (2.0 * xp.cos(beta))
    r_bp = r_p * xp.cos(alpha_t)
    r_bg = r_g * xp.cos(alpha_t)
    beta_b = xp.arcsin(xp.sin(beta) * xp.cos(an))
    p_bt = 2.0 * xp.pi * r_bp / zp
    inv_wt = involute(alpha_t) + 2.0 * (stage.x_p + stage.x_g) * xp.tan(an) / (zp + zg)
    alpha_wt = inverse_involute(inv_wt, alpha_t)
    a_w = (r_bp + r_bg) / xp.cos(alpha_wt)
    r_ap = r_p + (stage.h_a + stage.x_p) * mn if stage.r_a_p is None else stage.r_a_p
    r_ag = r_g + (stage.h_a + stage.x_g) * mn if stage.r_a_g is None else stage.r_a_g
    r_fp = r_p - (stage.tool_addendum - stage.x_p) * mn
    r_fg = r_g - (stage.tool_addendum - stage.x_g) * mn
    sp = xp.sqrt(xp.maximum(r_ap**2 - r_bp**2, 0.0))
    sg = xp.sqrt(xp.maximum(r_ag**2 - r_bg**2, 0.0))
    L_AB = (r_bp + r_bg) * xp.tan(alpha_wt)
    L_CD = sp + sg - L_AB  # = sp + sg - a_w sin(alpha_wt)
    L_AC = L_AB - sg
    L_AP = r_bp * xp.tan(alpha_wt)
    L_CP = L_AP - L_AC
    L_PD = L_CD - L_CP
    B = b * xp.tan(beta_b)
    eps_a = L_CD / p_bt
    eps_b = B / p_bt
    return StageGeometry(
        alpha_t=alpha_t, alpha_wt=alpha_wt, beta_b=beta_b, r_p=r_p, r_g=r_g, r_bp=r_bp,
        r_bg=r_bg, r_ap=r_ap, r_ag=r_ag, r_fp=r_fp, r_fg=r_fg, a_w=a_w, p_bt=p_bt,
        L_AB=L_AB, L_AC=L_AC, L_AP=L_AP, L_CP=L_CP, L_PD=L_PD, L_CD=L_CD, B=B,
        eps_a=eps_a, eps_b=eps_b, eps_g=eps_a + eps_b,
    )


def tip_thickness(stage, geom: StageGeometry):
    """Transverse tooth thickness at the tip circle of the pinion and the gear (m):
    `s_a = d_a (s_t / d + inv(alpha_t) - inv(alpha_a))`, `s_t = m_n (pi/2 + 2 x tan(alpha_n)) /
    cos(beta)` the transverse thickness on the reference circle, `cos(alpha_a) = r_b / r_a`
    (ISO 21771). A tooth with `s_a <= 0` is pointed: its flanks cross below the tip."""
    xp = array_namespace(stage.m_n, stage.alpha_n, stage.beta, stage.x_p, stage.x_g, geom)
    out = []
    for r, r_b, r_a, x in ((geom.r_p, geom.r_bp, geom.r_ap, stage.x_p), (geom.r_g, geom.r_bg, geom.r_ag, stage.x_g)):
        s_t = stage.m_n * (xp.pi / 2 + 2 * x * xp.tan(stage.alpha_n)) / xp.cos(stage.beta)
        alpha_a = xp.arccos(xp.clip(r_b / r_a, -1.0, 1.0))
        out.append(2 * r_a * (s_t / (2 * r) + involute(geom.alpha_t) - involute(alpha_a)))
    return tuple(out)


# samples of the tool's tip rounding in `form_roll` (graded toward the flank, where the
# generated point moves fastest); against 100,001 samples the undercut extent of a 10- to
# 14-tooth pinion is within 0.01 mm at 4096
N_ROUNDING = 4096
# an undercut shallower than this (m) is not counted: it lies inside the profile form
# tolerance of every ISO 1328-1 grade (f_falpha of grade 1 is about 1 um at module 1)
UNDERCUT_DEPTH = 1e-6


def form_roll(stage, geom: StageGeometry):
    """Roll length (m, along the line of action from each gear's base-circle tangent point)
    of the lowest point of the true involute of the pinion and the gear, cut by a basic rack
    (tool addendum `h_aP0 = stage.tool_addendum m_n`, tip rounding `rho_aP0 =
    stage.tool_tip_radius m_n`; docs/model/geometry.md): the larger of

    - the form point, where the rounding meets the straight flank: `rho_F = r sin(alpha_t) -
      (h_FfP - x m_n)/sin(alpha_t)`, `h_FfP = h_aP0 - rho_aP0 (1 - sin(alpha_n))` (ISO 21771);
    - the top of the undercut: the highest point of the involute that the rounding cuts more
      than `UNDERCUT_DEPTH` deep. The rounding's generated curve is its envelope in the gear's
      frame (the contact normal passes through the pitch point), in the transverse section,
      where the rounding is an ellipse.

    Contact below it (on the fillet) is tip-to-fillet (trochoid) interference."""
    args = (stage.alpha_n, stage.beta, stage.m_n, stage.tool_addendum, stage.tool_tip_radius, stage.x_p,
            stage.x_g, geom.r_p, geom.r_bp, geom.r_g, geom.r_bg, geom.alpha_t)
    return _form_roll(array_namespace(*args), *args)


def _form_roll(xp, an, beta, mn, tool_addendum, tool_tip_radius, x_p, x_g, r_p, r_bp, r_g, r_bg, at):
    out = []
    ha0, rho = tool_addendum * mn, tool_tip_radius * mn
    h_ff = ha0 - rho * (1 - xp.sin(an))
    t = xp.linspace(0.0, 1.0, N_ROUNDING) ** 4
    psi = an + (xp.pi / 2 - an) * t  # the rounding's normal angle, flank to tip
    for r, r_b, x in ((r_p, r_bp, x_p), (r_g, r_bg, x_g)):
        rho_f = r * xp.sin(at) - (h_ff - x * mn) / xp.sin(at)
        # rack frame: rolling line y = r (pitch point (0, r)), datum y0 = r + x m_n; the tool
        # tooth centred on x = 0, its right flank and rounding
        y0 = r + x * mn
        xc = xp.pi * mn / 4 - h_ff * xp.tan(an) - rho * xp.cos(an)
        yc = y0 - (ha0 - rho)
        qx = (xc + rho * xp.cos(psi)) / xp.cos(beta)
        qy = yc - rho * xp.sin(psi)
        nx, ny = xp.cos(psi) * xp.cos(beta), -xp.sin(psi)
        d = (qy - r) * nx / ny - qx  # rack travel at which the point is generated
        phi = -d / r  # the gear's rotation then
        cx = qx + d
        px = xp.cos(phi) * cx + xp.sin(phi) * qy
        py = -xp.sin(phi) * cx + xp.cos(phi) * qy
        R = xp.hypot(px, py)
        theta = xp.arctan2(px, py)  # from the tooth space's centre toward the flank
        s_t = mn * (xp.pi / 2 + 2 * x * xp.tan(an)) / xp.cos(beta)
        half_space = (xp.pi * mn / xp.cos(beta) - s_t) / (2 * r)
        a_R = xp.arccos(xp.clip(r_b / R, -1.0, 1.0))
        depth = (theta - half_space - involute(a_R) + involute(at)) * R * xp.cos(a_R)
        cut = (R > r_b) & (depth > UNDERCUT_DEPTH)
        roll = xp.sqrt(xp.maximum(R**2 - r_b**2, 0.0))
        out.append(xp.maximum(xp.maximum(rho_f, 0.0), xp.max(xp.where(cut, roll, 0.0))))
    return tuple(out)


def check_geometry(geom: StageGeometry, n_pairs: int, name: str = "stage", carrier=None, stage=None):
    """Reject impossible geometry (docs/model/geometry.md).

    Eagerly raises `ValueError`; under `jit` attaches `eqx.error_if` to `carrier`
    (returned; use it). Checks: tip radius above base radius, no interference at either
    gear (`L_AC > 0`: contact starts outside the pinion's base circle; `L_AD < L_AB`: it
    ends outside the gear's), transverse contact ratio >= 1, enough pairs tracked
    (`n_pairs * p_bt >= L_CD + B`), finite values; with `stage`, radial clearance
    between each tip and the other gear's root circle, no tip-to-fillet (trochoid)
    interference (contact starts above `form_roll` on both gears), and teeth that are not
    pointed (`tip_thickness` > 0).
    """
    mm = 1e3
    xp = array_namespace(geom)

    def fmt(x):
        try:
            return f"{float(x):.6g}"
        except Exception:  # traced
            return "<traced>"
    checks = [
        (~xp.isfinite(xp.stack([geom.L_CD, geom.L_AC, geom.eps_a, geom.p_bt])).all(),
         f"{name}: geometry is not finite (L_CD = {fmt(geom.L_CD * mm)} mm, eps_alpha = {fmt(geom.eps_a)}); check module, helix angle, face width and profile shift for NaN/inf"),
        ((geom.r_ap <= geom.r_bp) | (geom.r_ag <= geom.r_bg),
         f"{name}: tip radius must exceed the base radius (pinion r_a = {fmt(geom.r_ap * mm)} mm vs r_b = {fmt(geom.r_bp * mm)} mm, gear r_a = {fmt(geom.r_ag * mm)} mm vs r_b = {fmt(geom.r_bg * mm)} mm)"),
        (geom.L_AC <= 0.0,
         f"{name}: interference, L_AC = {fmt(geom.L_AC * mm)} mm <= 0: contact would start inside the pinion base circle; give the pinion a positive profile shift (x_p > 0, e.g. V-zero x_p = -x_g) or reduce the gear tip radius"),
        (geom.L_AC + geom.L_CD >= geom.L_AB,
         f"{name}: interference, the pinion tip reaches the line of action at L_AD = {fmt((geom.L_AC + geom.L_CD) * mm)} mm"
         f" >= L_AB = {fmt(geom.L_AB * mm)} mm: contact would end inside the gear base circle; give the gear a positive "
         "profile shift or reduce the pinion tip radius"),
        (geom.eps_a < 1.0,
         f"{name}: transverse contact ratio eps_alpha = {fmt(geom.eps_a)} < 1: the teeth lose contact; increase the addendum coefficient or the number of teeth"),
        (n_pairs * geom.p_bt < geom.L_CD + geom.B - 1e-12,
         f"{name}: n_pairs = {n_pairs} tracked pairs is fewer than the total contact ratio eps_gamma = {fmt(geom.eps_g)}; use n_pairs >= ceil(eps_gamma)"),
    ]
    if stage is not None:
        for gear, s_a in zip(("pinion", "gear"), tip_thickness(stage, geom)):
            checks.append((s_a <= 0.0, f"{name}: the {gear} teeth are pointed: tip thickness s_a = {fmt(s_a * mm)} mm "
                           "<= 0 (the flanks cross below the tip circle); reduce its addendum (h_a) or its profile "
                           "shift (x)"))
        for gear, other, tip, root in (("pinion", "gear", geom.r_ag, geom.r_fp), ("gear", "pinion", geom.r_ap, geom.r_fg)):
            checks.append((geom.a_w - tip - root <= 0.0,
                           f"{name}: the {other} tip (r_a = {fmt(tip * mm)} mm) reaches the {gear} root circle (r_f = "
                           f"{fmt(root * mm)} mm) at a centre distance of {fmt(geom.a_w * mm)} mm: radial clearance "
                           f"{fmt((geom.a_w - tip - root) * mm)} mm <= 0; reduce the addendum (h_a) or deepen the "
                           "tool (tool_addendum_coefficient)"))
        f_p, f_g = form_roll(stage, geom)
        sap_g = geom.L_AB - geom.L_AC - geom.L_CD
        for gear, other, sap, f in (("pinion", "gear", geom.L_AC, f_p), ("gear", "pinion", sap_g, f_g)):
            checks.append((sap < f, f"{name}: tip-to-fillet interference: the {other} tip meets the {gear} "
                           f"{fmt(sap * mm)} mm along the line of action from its base circle, below the lowest "
                           f"point of its involute at {fmt(f * mm)} mm (the fillet or undercut the tool leaves); "
                           f"reduce the {other}'s addendum or tip radius, shift the {gear} (larger x) or give a "
                           "smaller tool tip radius (tool_tip_radius_coefficient)"))
    for bad, msg in checks:
        carrier = check(bad, msg, carrier)
    return carrier
