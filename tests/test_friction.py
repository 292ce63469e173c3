import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax.dynamics import build_model, stage_state, static_equilibrium
from gearjax.friction import contact_kinematics, effective_modulus, xu_kahraman_mu


def test_viscosity_catalogue_points():
    oil = gj.Oil()
    assert float(oil.kinematic_viscosity(313.15)) == pytest.approx(320e-6, rel=1e-10)
    assert float(oil.kinematic_viscosity(373.15)) == pytest.approx(23.5e-6, rel=1e-10)
    # PHYSICS.md 4: EP 320 at 60 degC ~ 94 cP
    assert float(oil.dynamic_viscosity(333.15)) * 1e3 == pytest.approx(94, abs=1.0)
    # monotone decreasing with temperature
    T = jnp.linspace(280, 400, 50)
    assert bool(jnp.all(jnp.diff(oil.dynamic_viscosity(T)) < 0))


def mu_along_path(gb, op, j, n=401):
    s = gb.stages[j]
    g = s.geometry()
    ratios = gb.speed_ratios()
    w_in = op.speed
    T_p = op.load_torque * ratios[-1] * (1.0 if j == 0 else gb.stages[0].z_g / gb.stages[0].z_p)
    Fn = T_p / g.r_bp / jnp.cos(g.beta_b)
    Lm = g.eps_a * s.b / jnp.cos(g.beta_b)
    u = jnp.linspace(0.0, g.L_CD, n)
    kin = contact_kinematics(u, g, w_in * ratios[1 + 2 * j], w_in * ratios[2 + 2 * j], Fn / Lm,
                             effective_modulus(s.young_modulus, s.poisson_ratio, s.young_modulus, s.poisson_ratio))
    eta = gb.oil.dynamic_viscosity(op.oil_temperature)
    mu = xu_kahraman_mu(kin.p_hertz, kin.srr, kin.v_e, eta, kin.radius, s.roughness)
    return u, kin, mu, g


def test_ehl_zero_at_pitch_and_sign_reversal(thesis):
    gb, op = thesis  # 24.75 Hz input, 316 N m output = 86 N m input, 60 degC
    for j in range(2):
        u, kin, mu, g = mu_along_path(gb, op, j)
        mu_pitch = xu_kahraman_mu(kin.p_hertz[0], jnp.asarray(0.0), kin.v_e[0], 0.094, kin.radius[0], 0.07e-6)
        assert float(mu_pitch) == 0.0
        # sliding speed is zero at the pitch point
        kp = contact_kinematics(g.L_CP, g, op.speed * gb.speed_ratios()[1 + 2 * j], op.speed * gb.speed_ratios()[2 + 2 * j], 1e5, 2.26e11)
        assert abs(float(kp.v_s)) < 1e-12
        signed = mu * jnp.sign(kin.v_s)
        before, after = np.asarray(signed[u < g.L_CP - 1e-4]), np.asarray(signed[u > g.L_CP + 1e-4])
        assert np.all(before < 0) and np.all(after > 0)


def test_ehl_magnitudes_in_physics_md_ranges(thesis):
    gb, op = thesis
    # PHYSICS.md 4: stage 1 mu = 0.025-0.057, stage 2 ~0.05-0.08 (max along the path), 10 % allowance
    _, _, mu1, _ = mu_along_path(gb, op, 0)
    _, _, mu2, _ = mu_along_path(gb, op, 1)
    assert 0.025 <= float(mu1.max()) <= 0.057 * 1.1
    assert 0.05 <= float(mu2.max()) <= 0.08 * 1.1
    # MPa instead of GPa would give nonsense: guard the unit convention
    assert float(mu1.max()) > 0.01


def test_mu_gradient_finite_at_pitch():
    g = jax.grad(lambda sr: xu_kahraman_mu(5e8, sr, 5.0, 0.094, 7e-3, 0.07e-6), argnums=0)
    assert float(g(0.0)) == 0.0
    assert np.isfinite(float(g(1e-3)))


@pytest.mark.parametrize("model", [gj.NoFriction(), gj.ConstantFriction(mu=0.05), gj.XuKahramanEHL()])
def test_friction_power_is_dissipative(thesis, model):
    gb, op = thesis
    m = build_model(gb, op)
    q0 = np.asarray(static_equilibrium(m))
    rng = np.random.default_rng(1)
    for _ in range(40):
        t = rng.uniform(0, 0.1)
        q = q0.copy()  # loaded mesh (static deflection ~ 5 um) plus a perturbation
        q[6:] += rng.normal(0, 3e-7, 12)
        q[1:5] += rng.normal(0, 1e-6, 4) / 30e-3
        v = np.zeros(18)
        v[:6] = rng.normal(0, 1.0, 6)  # speed fluctuations
        for j in range(2):
            st = stage_state(m, j, t, jnp.asarray(q), jnp.asarray(v), model)
            assert float(st.friction_power) <= 0.0
            # power balance: friction power = -T_fp w_p + T_fg w_g
            ip, ig = (1, 2) if j == 0 else (3, 4)
            wp, wg = m.omega_nom[ip] + v[ip], m.omega_nom[ig] + v[ig]
            assert float(-st.friction_torque_p * wp + st.friction_torque_g * wg) == pytest.approx(float(st.friction_power), rel=1e-9, abs=1e-12)
            if isinstance(model, gj.NoFriction):
                assert float(st.friction_power) == 0.0
            else:
                assert float(st.force) > 0 and float(st.friction_power) < 0.0
    # a tensile mesh force (no contact) carries no friction
    st = stage_state(m, 0, 0.0, jnp.asarray(-q0), jnp.zeros(18), model)
    assert float(st.force) < 0 and float(st.friction_power) == 0.0
