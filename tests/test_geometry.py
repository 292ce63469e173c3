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
