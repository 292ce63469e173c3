import jax
import jax.numpy as jnp
import pytest

import gearjax as gj
from gearjax.model.stiffness import equivalent_mass, potential_energy_stiffness


def test_iso6336_thesis_stage1(thesis):
    gb, _ = thesis
    iso = gj.iso6336_stiffness(gb.stages[0])
    # docs/model/stiffness.md: c_gamma_alpha = 20.1 N/(mm um) for stage 1
    assert float(iso["c_gamma_alpha"]) / 1e9 == pytest.approx(20.1, abs=0.05)
    s = gb.stages[0]
    g = s.geometry()
    # k_l mean(L_sum) = c_gamma_alpha b
    assert float(iso["k_l"] * g.eps_a * s.b / jnp.cos(g.beta_b)) == pytest.approx(float(iso["c_gamma_alpha"] * s.b), rel=1e-12)
    assert float(iso["c_gamma_alpha"] * s.b) == pytest.approx(5.0e8, rel=0.01)


def test_iso6336_thesis_stage2(thesis):
    gb, _ = thesis
    iso = gj.iso6336_stiffness(gb.stages[1])
    # the design notes quoted 17.4 N/(mm um) (docs/model/validation.md); the formula with the thesis geometry gives 17.7
    # (x = +-0.154; 17.70 with x = 0 too), within 2 %: see the README's model notes.
    assert float(iso["c_gamma_alpha"]) / 1e9 == pytest.approx(17.4, rel=0.02)
    assert float(iso["k_l"]) == pytest.approx(1.1e10, rel=0.05)


def test_potential_energy_estimate(thesis):
    gb, _ = thesis
    for s in gb.stages:
        kl, k_pair = gj.potential_energy_stiffness_density(s)
        kl_long, k_long = gj.potential_energy_stiffness_density(s, cut_at_root=False)
        c_th = gj.iso6336_stiffness(s)["c_th"]
        # integrating the involute down to the base circle makes a longer, softer tooth
        assert bool(jnp.all(k_long < k_pair))
        # single-pair stiffness is highest mid-path and lower at both ends of the path
        mid = k_pair[k_pair.size // 2]
        assert float(mid) > float(k_pair[0]) and float(mid) > float(k_pair[-1])
        # plausibility against ISO: the design notes expected "about half of c'_th". Measured on
        # the thesis gearbox: k_pair / c'_th = 0.50-0.74 (stage 1) and 0.55-0.86 (stage 2)
        # cut at the root circle, 0.39-0.58 and 0.49-0.78 down to the base circle.
        for k in (k_pair, k_long):
            assert 0.3 < float(k.min() / c_th) and float(k.max() / c_th) < 0.9


def test_potential_energy_hertz_term_and_gradient(thesis):
    gb, _ = thesis
    s = gb.stages[0]
    g = s.geometry()
    import equinox as eqx

    # every compliance term is proportional to 1/E at fixed nu, so d k / dE = k / E
    def k(E):
        return potential_energy_stiffness(eqx.tree_at(lambda t: t.young_modulus, s, E), g.L_CP, s.bore_radius_p, s.bore_radius_g)
    E0 = 206e9
    assert float(jax.grad(k)(E0)) == pytest.approx(float(k(E0)) / E0, rel=1e-9)


def test_equivalent_mass_units():
    # two identical disks: m_e = I / (2 r^2)
    assert float(equivalent_mass(0.05, 0.05, 1e-3, 1e-3)) == pytest.approx(1e-3 / (2 * 0.05**2))
