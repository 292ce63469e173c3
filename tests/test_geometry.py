import math

import equinox as eqx
import jax
import numpy as np
import pytest

import gearjax as gj
from gearjax.model.geometry import check_geometry


def stage_kwargs(stage_no):
    if stage_no == 1:
        return dict(z_p=58, z_g=47, m_n=1.25e-3, beta=math.radians(27), b=25e-3, mass_p=0.9, mass_g=0.58)
    return dict(z_p=13, z_g=59, m_n=2.0e-3, beta=math.radians(13), b=36e-3, mass_p=0.4, mass_g=3.62)


def test_thesis_geometry_matches_physics_md(thesis):
    gb, _ = thesis
    g1, g2 = (s.geometry() for s in gb.stages)
    deg, mm = math.degrees, 1e3
    # docs/model/geometry.md checked values
    assert deg(g1.alpha_t) == pytest.approx(22.2197, abs=1e-4)
    assert deg(g2.alpha_t) == pytest.approx(20.4829, abs=1e-4)
    assert float(g1.r_bp) * mm == pytest.approx(37.663, abs=1e-3)
    assert float(g1.r_bg) * mm == pytest.approx(30.520, abs=1e-3)
    assert float(g2.r_bp) * mm == pytest.approx(12.498, abs=1e-3)
    assert float(g2.r_bg) * mm == pytest.approx(56.724, abs=1e-3)
    assert deg(g1.beta_b) == pytest.approx(25.2527, abs=1e-4)
    assert deg(g2.beta_b) == pytest.approx(12.2035, abs=1e-4)
    assert float(g1.p_bt) * mm == pytest.approx(4.0801, abs=1e-4)
    assert float(g2.p_bt) * mm == pytest.approx(6.0408, abs=1e-4)
    assert float(g1.eps_b) == pytest.approx(2.890, abs=1e-3)
    assert float(g2.eps_b) == pytest.approx(1.289, abs=1e-3)
    assert float(g1.B) * mm == pytest.approx(11.792, abs=1e-3)
    assert float(g2.B) * mm == pytest.approx(7.786, abs=1e-3)
    assert float(g1.eps_a) == pytest.approx(1.669, abs=1e-3)
    assert float(g2.eps_a) == pytest.approx(1.521, abs=1e-3)
    assert float(g1.L_CD) * mm == pytest.approx(6.810, abs=1e-3)
    assert float(g2.L_CD) * mm == pytest.approx(9.188, abs=1e-3)
    assert float(g1.L_AC) * mm == pytest.approx(12.010, abs=1e-3)
    assert float(g1.L_CP) * mm == pytest.approx(3.376, abs=1e-3)
    assert float(g1.L_PD) * mm == pytest.approx(3.434, abs=1e-3)
    assert float(g2.L_AC) * mm == pytest.approx(0.231, abs=1e-3)
    assert float(g2.L_CP) * mm == pytest.approx(4.438, abs=1e-3)
    assert float(g2.L_PD) * mm == pytest.approx(4.750, abs=1e-3)
    assert float(g1.r_ap) * mm == pytest.approx(42.103, abs=1e-3)
    assert float(g1.r_ag) * mm == pytest.approx(34.387, abs=1e-3)
    assert [s.n_pairs for s in gb.stages] == [5, 3]


def test_standard_teeth_stage1_contact_ratio():
    s = gj.GearStage(**stage_kwargs(1))
    assert float(s.geometry().eps_a) == pytest.approx(1.485, abs=1e-3)
    # without profile shift the working pressure angle is the transverse one
    assert float(s.geometry().alpha_wt) == pytest.approx(float(s.geometry().alpha_t), abs=1e-14)


def test_profile_shift_working_pressure_angle_solves_involute_equation():
    s = gj.GearStage(**stage_kwargs(2), x_p=0.4, x_g=0.1)
    g = s.geometry()
    lhs = math.tan(float(g.alpha_wt)) - float(g.alpha_wt)
    rhs = math.tan(float(g.alpha_t)) - float(g.alpha_t) + 2 * 0.5 * math.tan(math.radians(20)) / 72
    assert lhs == pytest.approx(rhs, rel=1e-12)
    assert float(g.a_w) > float(g.r_bp + g.r_bg) / math.cos(g.alpha_t)


def test_stage2_standard_teeth_interference():
    with pytest.raises(ValueError, match=r"interference, L_AC = -0.50[89]\d* mm"):
        gj.GearStage(**stage_kwargs(2))


def test_spur_gear_geometry():
    kw = stage_kwargs(1) | dict(beta=0.0)
    s = gj.GearStage(**kw)
    g = s.geometry()
    assert s.spur
    assert float(g.eps_b) == 0.0 and float(g.beta_b) == 0.0
    assert s.n_pairs == math.ceil(float(g.eps_a))


@pytest.mark.parametrize("field,value,match", [
    ("m_n", 0.0, "m_n = 0.0"), ("m_n", -1e-3, "m_n = -0.001"), ("b", float("nan"), "b = nan"),
    ("b", -0.01, "b = -0.01"), ("mass_p", 0.0, "mass_p"), ("z_p", 4, "z_p = 4"), ("z_g", 3, "z_g = 3"),
    ("z_p", 12.5, "integers"), ("beta", math.radians(60), "beta"),
])
def test_invalid_stage_parameters(field, value, match):
    kw = stage_kwargs(1) | {field: value}
    with pytest.raises(ValueError, match=match):
        gj.GearStage(**kw)


def test_contact_ratio_below_one_rejected():
    with pytest.raises(ValueError, match=r"contact ratio eps_alpha = 0.69\d* < 1"):
        gj.GearStage(**stage_kwargs(1), h_a=0.45)


def test_too_few_pairs_rejected():
    with pytest.raises(ValueError, match="n_pairs = 3 tracked pairs is fewer"):
        gj.GearStage(**stage_kwargs(1), n_pairs=3)


def test_nan_profile_shift_rejected():
    with pytest.raises(ValueError, match="x_p = nan"):
        gj.GearStage(**stage_kwargs(1), x_p=float("nan"))


def test_geometry_check_fires_under_jit():
    good = gj.GearStage(**stage_kwargs(2), x_p=0.154, x_g=-0.154)

    @jax.jit
    def l_cd(x_p):
        s = eqx.tree_at(lambda s: (s.x_p, s.x_g), good, (x_p, -x_p))
        g = s.geometry()
        return check_geometry(g, s.n_pairs, "stage 2", g.L_CD)

    assert float(l_cd(0.154)) * 1e3 == pytest.approx(9.188, abs=1e-3)
    with pytest.raises(Exception, match="interference"):
        jax.block_until_ready(l_cd(0.0))


def test_geometry_is_differentiable():
    s = gj.GearStage(**stage_kwargs(1))
    d = jax.grad(lambda b: eqx.tree_at(lambda s: s.b, s, b).geometry().eps_b)(25e-3)
    # eps_b = b sin(beta)/(pi m_n)
    assert float(d) == pytest.approx(math.sin(math.radians(27)) / (math.pi * 1.25e-3), rel=1e-10)
    assert np.isfinite(float(jax.grad(lambda x: eqx.tree_at(lambda s: s.x_p, s, x).geometry().L_CD)(0.1)))


def test_tip_thickness_and_pointed_teeth():
    """Tip thickness by hand: z = 20, m = 1 mm, alpha = 20 deg, x = 0, h_a = 1 gives
    s_a = 22 (pi/40 + inv 20 deg - inv 31.321 deg) mm = 22 (0.078540 + 0.014904 - 0.061859)
    mm = 0.6949 mm (cos alpha_a = 9.3969/11). Pointed teeth (profile shift or addendum far too
    large) and interference at the gear (the pinion tip inside the gear's base circle)
    are errors that say what to change."""
    from gearjax.model.geometry import tip_thickness

    s = gj.GearStage(20, 40, 1e-3, 0.0, 10e-3, 0.1, 0.4, h_a=1.0)
    rp = 10e-3
    rb, ra = rp * math.cos(math.radians(20)), 11e-3
    aa = math.acos(rb / ra)
    hand = 2 * ra * (math.pi / 2e3 / (2 * rp) + (math.tan(math.radians(20)) - math.radians(20)) - (math.tan(aa) - aa))
    assert hand == pytest.approx(0.6949e-3, abs=0.05e-6)
    assert float(tip_thickness(s, s.geometry())[0]) == pytest.approx(hand, rel=1e-12)
    with pytest.raises(ValueError, match=r"stage: the pinion teeth are pointed: tip thickness s_a = -1.68\d* mm"):
        gj.GearStage(58, 47, 1.25e-3, math.radians(27), 25e-3, 0.9, 0.58, h_a=3.0)
    with pytest.raises(ValueError, match=r"stage: the gear teeth are pointed: tip thickness s_a = -0.179\d* mm"):
        gj.GearStage(58, 47, 1.25e-3, math.radians(27), 25e-3, 0.9, 0.58, x_p=3.0, x_g=3.0)
    with pytest.raises(ValueError, match=r"interference, the pinion tip reaches the line of action at L_AD"):
        gj.GearStage(40, 13, 2e-3, 0.0, 20e-3, 1.0, 0.2, x_p=0.0, x_g=0.0, h_a=1.0)


def _swept_depth(z, m_n, alpha_n, x, roll, h_a0=1.25, rho_a0=0.38):
    """Independent of `form_roll`: how deep (m) a spur basic rack, moved through many
    positions, cuts into the involute point at `roll` from the base circle (largest
    penetration of the point into the tool over the positions; <= 0: not cut)."""
    r = z * m_n / 2
    r_b = r * math.cos(alpha_n)
    inv = lambda a: math.tan(a) - a  # noqa: E731
    R = math.hypot(r_b, roll)
    half_space = (math.pi * m_n - m_n * (math.pi / 2 + 2 * x * math.tan(alpha_n))) / (2 * r)
    th = half_space + inv(math.acos(r_b / R)) - inv(alpha_n)
    px, py = R * math.sin(th), R * math.cos(th)
    phi = np.linspace(-1.0, 1.0, 2_000_001) * 2 * math.pi / z
    X = np.cos(phi) * px - np.sin(phi) * py + r * phi  # rack frame
    Y = np.sin(phi) * px + np.cos(phi) * py
    y0, rho = r + x * m_n, rho_a0 * m_n
    h_ff = (h_a0 - rho_a0 * (1 - math.sin(alpha_n))) * m_n
    xc, yc = math.pi * m_n / 4 - h_ff * math.tan(alpha_n) - rho * math.cos(alpha_n), y0 - (h_a0 * m_n - rho)
    h = y0 - Y
    flank = (math.pi * m_n / 4 - h * math.tan(alpha_n) - np.abs(X)) * math.cos(alpha_n)
    corner = np.where(np.abs(X) > xc, rho - np.hypot(np.abs(X) - xc, Y - yc), h_a0 * m_n - h)
    return float(np.where(h <= h_ff, flank, np.where(h <= h_a0 * m_n, corner, -1.0)).max())


def test_form_roll_against_the_standard_and_a_swept_rack():
    """The lowest involute point: without undercut it is the form point of ISO 21771 (the
    thesis stage-1 pinion, by hand: alpha_t = 22.2197 deg, r = 72.5 / (2 cos 27 deg) =
    40.6843 mm, h_FfP = (1.25 - 0.25 (1 - sin 20 deg)) 1.25 mm = 1.35688 mm, rho_F =
    r sin alpha_t - h_FfP / sin alpha_t = 15.3851 - 3.5881 = 11.7970 mm); with undercut (a 10-tooth spur pinion,
    profile A) it is where an independent swept-rack computation stops cutting deeper than
    1 um, within 0.02 mm."""
    from gearjax.model.geometry import UNDERCUT_DEPTH, form_roll

    s = gj.GearStage(**stage_kwargs(1), h_a=1.135)
    g = s.geometry()
    at, r = float(g.alpha_t), float(g.r_p)
    h_ff = (1.25 - 0.25 * (1 - math.sin(math.radians(20)))) * 1.25e-3
    assert math.degrees(at) == pytest.approx(22.2197, abs=1e-4) and r * 1e3 == pytest.approx(40.6843, abs=1e-4)
    assert float(form_roll(s, g)[0]) == pytest.approx(r * math.sin(at) - h_ff / math.sin(at), rel=1e-12)
    assert float(form_roll(s, g)[0]) * 1e3 == pytest.approx(11.7970, abs=1e-4)

    from types import SimpleNamespace

    from gearjax.model.geometry import stage_geometry

    def pinion(z):  # the fields form_roll reads (a GearStage of it would interfere with any gear)
        st = SimpleNamespace(z_p=z, z_g=60, m_n=2e-3, alpha_n=math.radians(20), beta=0.0, b=20e-3, x_p=0.0, x_g=0.0,
                             h_a=1.0, r_a_p=None, r_a_g=None, tool_addendum=1.25, tool_tip_radius=0.38)
        return st, stage_geometry(st)

    a = math.radians(20)
    f = float(form_roll(*pinion(10))[0])
    assert 0.5e-3 < f < 1.5e-3  # the standard form point lies inside the base circle (rho_F < 0)
    assert _swept_depth(10, 2e-3, a, 0.0, f - 0.02e-3) > UNDERCUT_DEPTH
    assert _swept_depth(10, 2e-3, a, 0.0, f + 0.02e-3) < UNDERCUT_DEPTH
    # profile A: h_FfP = 1.0 m_n, so the rack's straight flank undercuts below z = 2 /
    # sin^2(20 deg) = 17.1; at module 2 the swept rack cuts 2.1 um deep at 13 teeth, 0.87 um
    # at 14 and 0.035 um at 16 (`_swept_depth` at 0.01 mm roll), and only > 1 um counts
    assert _swept_depth(13, 2e-3, a, 0.0, 0.01e-3) > UNDERCUT_DEPTH > _swept_depth(14, 2e-3, a, 0.0, 0.01e-3)
    for z, cut in ((13, True), (14, False), (16, False)):
        st, g = pinion(z)
        rho_f = float(g.r_p) * math.sin(a) - 2e-3 / math.sin(a)
        assert (float(form_roll(st, g)[0]) > max(rho_f, 0.0)) == cut, z


def test_tip_to_fillet_interference_and_clearance_are_errors():
    """The thesis stage 1 (h_a = 1.135, docs/model/geometry.md) meshes above both fillets
    when cut by a profile-C rack (rho_aP0 = 0.25 m_n); a profile-A rack (0.38) leaves the
    fillets 0.07 mm (pinion) and 0.13 mm (gear) above where the tips reach. A tip that
    reaches the other root circle, and a tool rounding that does not fit the tool's tip,
    are errors too. Under jit the check is traced."""
    gj.GearStage(**stage_kwargs(1), h_a=1.135)
    with pytest.raises(ValueError, match=r"stage 1: tip-to-fillet interference: the gear tip meets the pinion 12.0096\d* "
                       r"mm .* below the lowest point of its involute at 12.0798\d* mm"):
        gj.GearStage(**stage_kwargs(1), h_a=1.135, tool_tip_radius=0.38, name="stage 1")
    with pytest.raises(ValueError, match=r"radial clearance -0.0625 mm <= 0"):
        gj.GearStage(**stage_kwargs(1), h_a=1.3, tool_addendum=1.25, tool_tip_radius=0.0)
    with pytest.raises(ValueError, match=r"tool_tip_radius = 0.5: the tip rounding does not fit .* allowed up to 0.47"):
        gj.GearStage(**stage_kwargs(1), tool_tip_radius=0.5)
    with pytest.raises(ValueError, match=r"tool_addendum = 'x': must be a number from 0.5 to 3"):
        gj.GearStage(**stage_kwargs(1), tool_addendum="x")
    good = gj.GearStage(**stage_kwargs(1), h_a=1.135)

    @jax.jit
    def checked(h_a):
        s = eqx.tree_at(lambda s: s.h_a, good, h_a)
        g = s.geometry()
        return check_geometry(g, s.n_pairs, "stage 1", g.L_CD, stage=s)

    assert np.isfinite(float(checked(1.135)))
    with pytest.raises(Exception, match="tip-to-fillet interference"):
        jax.block_until_ready(checked(1.2))


def test_the_gearbox_file_names_the_tool(tmp_path):
    text = gj.files.gearbox_file.default_gearbox_path().read_text()
    f = tmp_path / "tool.toml"
    f.write_text(text.replace("addendum_coefficient = 1.135", "addendum_coefficient = 1.135\ntool_tip_radius_coefficient = 0.38", 1))
    with pytest.raises(gj.files.gearbox_file.GearboxFileError, match=r"tool.toml: \[stage 1\] stage 1: tip-to-fillet"):
        gj.load_gearbox(f)
    f.write_text(text.replace("addendum_coefficient = 1.135", "addendum_coefficient = 1.135\ntool_addendum_coefficient = 9", 1))
    with pytest.raises(gj.files.gearbox_file.GearboxFileError, match=r"\[stage 1\] tool_addendum_coefficient = 9"):
        gj.load_gearbox(f)


def test_concrete_geometry_is_numpy_and_agrees_with_the_traced_path(thesis):
    """A concrete stage's geometry computes with NumPy (no program per operation); under
    `jit` the same formulas run in JAX. They agree to rounding: their transcendental
    functions are not the same to the bit, and L_CD, a difference of lengths several times
    larger, and what is divided by it carry that to about 1e-15 relative."""
    from gearjax.model.geometry import stage_geometry

    gb, _ = thesis
    for st in gb.stages:
        eager = stage_geometry(st)
        traced = jax.jit(stage_geometry)(st)
        assert all(isinstance(v, (np.ndarray, np.generic)) for v in eager)
        for name in eager._fields:
            e, t = float(getattr(eager, name)), float(getattr(traced, name))
            assert abs(e - t) <= 1e-14 * abs(t), (name, e, t)
