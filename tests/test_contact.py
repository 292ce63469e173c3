import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax.model.contact import flank_segments, mean_contact_length


def brute_force_length(DL, g, delta, b, n_samples=200_000):
    """Sample points along the face width of a contact line and count those in the zone."""
    z = (np.arange(n_samples) + 0.5) / n_samples * b  # axial position on the face
    u = DL - z * math.tan(float(g.beta_b))  # transverse position of that point
    inside = (u >= delta) & (u <= float(g.L_CD))
    return inside.sum() * (b / n_samples) / math.cos(float(g.beta_b))


@pytest.mark.parametrize("stage_index", [0, 1])  # stage 1: B > L_CD, stage 2: B < L_CD
@pytest.mark.parametrize("wear_ratio", [0.0, 0.06])
def test_closed_form_equals_brute_force(thesis, stage_index, wear_ratio):
    gb, _ = thesis
    s = gb.stages[stage_index]
    g = s.geometry()
    assert (float(g.B) > float(g.L_CD)) == (stage_index == 0)
    delta = wear_ratio * float(g.L_CD)
    rng = np.random.default_rng(0)
    for s_along in rng.uniform(0, 10 * float(g.p_bt), 25):
        DL = gj.pair_positions(s_along, g.p_bt, s.n_pairs)
        L = np.asarray(gj.contact_line_lengths(DL, g, delta, False, s.b))
        ref = [brute_force_length(float(d), g, delta, float(s.b)) for d in np.asarray(DL)]
        np.testing.assert_allclose(L, ref, atol=float(s.b) * 2e-5)


@pytest.mark.parametrize("stage_index", [0, 1])
@pytest.mark.parametrize("wear_ratio", [0.0, 0.1])
def test_mean_contact_length(thesis, stage_index, wear_ratio):
    gb, _ = thesis
    s = gb.stages[stage_index]
    g = s.geometry()
    delta = wear_ratio * float(g.L_CD)
    s_grid = jnp.linspace(0.0, float(g.p_bt), 4000, endpoint=False)
    L = jax.vmap(lambda x: jnp.sum(gj.contact_line_lengths(gj.pair_positions(x, g.p_bt, s.n_pairs), g, delta, False, s.b)))(s_grid)
    expected = (float(g.L_CD) - delta) / float(g.p_bt) * float(s.b) / math.cos(float(g.beta_b))
    assert float(jnp.mean(L)) == pytest.approx(expected, rel=1e-6)
    assert float(mean_contact_length(g, delta, s.b, False)) == pytest.approx(expected, rel=1e-12)
    if wear_ratio == 0.0:
        assert expected == pytest.approx(float(g.eps_a * s.b / jnp.cos(g.beta_b)), rel=1e-12)
        ripple = (float(L.max()) - float(L.min())) / 2 / expected
        # docs/model/contact.md: about +-1.3 % (stage 1) and +-7 % (stage 2)
        assert ripple == pytest.approx([0.013, 0.07][stage_index], rel=0.25)


def test_flanks_add_up_to_total(thesis):
    gb, _ = thesis
    for s in gb.stages:
        g = s.geometry()
        for delta in (0.0, 0.05 * float(g.L_CD), 1.2 * float(g.L_CP)):
            for x in np.linspace(0, 3 * float(g.p_bt), 17):
                DL = gj.pair_positions(x, g.p_bt, s.n_pairs)
                left, right = flank_segments(DL, g, delta, False, s.b)
                total = gj.contact_line_lengths(DL, g, delta, False, s.b)
                np.testing.assert_allclose(left.length + right.length, total, atol=1e-15)
                # Gauss points lie inside their flank
                on = left.length > 0
                assert np.all(np.asarray(left.u)[np.asarray(on)] <= float(jnp.maximum(g.L_CP, delta)) + 1e-15)
                on = right.length > 0
                assert np.all(np.asarray(right.u)[np.asarray(on)] >= float(jnp.maximum(g.L_CP, delta)) - 1e-15)


def test_spur_limit():
    s = gj.GearStage(58, 47, 1.25e-3, 0.0, 25e-3, 0.9, 0.58, h_a=1.135)
    g = s.geometry()
    DL = gj.pair_positions(0.3e-3, g.p_bt, s.n_pairs)
    L = np.asarray(gj.contact_line_lengths(DL, g, 0.0, True, s.b))
    inside = (np.asarray(DL) >= 0) & (np.asarray(DL) < float(g.L_CD))
    np.testing.assert_array_equal(L, np.where(inside, 25e-3, 0.0))
    # a helical gear with a tiny helix angle tends to the spur result
    s2 = gj.GearStage(58, 47, 1.25e-3, 1e-7, 25e-3, 0.9, 0.58, h_a=1.135)
    g2 = s2.geometry()
    x = 1.0e-3
    L2 = float(jnp.sum(gj.contact_line_lengths(gj.pair_positions(x, g2.p_bt, s2.n_pairs), g2, 0.0, False, s2.b)))
    L1 = float(jnp.sum(gj.contact_line_lengths(gj.pair_positions(x, g.p_bt, s.n_pairs), g, 0.0, True, s.b)))
    assert L2 == pytest.approx(L1, rel=1e-4)
