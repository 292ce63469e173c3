"""Manufacturing errors (gearjax.model.errors): ISO 1328-1 tolerances, the contact law, the
pair-by-pair mesh against the exact model, runout and pitch deviations against quasi-static
theory, and the JAX transformations through them."""

import argparse
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax.cli import _load
from gearjax.files.gearbox_file import GearboxFileError, gearbox_from_dict, read_gearbox_file, set_values
from gearjax.model import dynamics as D
from gearjax.model.errors import GearErrors, draw_gear_errors, gear_tolerances, segment_means, smooth_ramp, with_gear_errors
from gearjax.signal.spectrum import frame_dtft

GB = gj.thesis_gearbox()
OP = gj.OperatingPoint.from_human(1485.0, 316.0, 60.0)
UM = 1e-6

# ISO 1328-1:2013 tolerances (um) of the thesis gears, computed by hand from the standard's
# formulas (docs/model/errors.md shows the arithmetic): {(stage, gear): {grade: (f_pT, F_pT, F_aT, F_rT)}}
HAND = {
    (1, "pinion"): {5: (5.5, 18, 7.5, 16), 6: (8.0, 25, 10, 23), 8: (16, 51, 21, 46)},
    (1, "gear"): {5: (5.5, 17, 7.5, 16), 6: (8.0, 25, 10, 22), 8: (16, 49, 21, 44)},
    (2, "pinion"): {5: (6.0, 16, 8.0, 15), 6: (8.0, 23, 11, 21), 8: (16, 46, 22, 41)},
    (2, "gear"): {5: (6.0, 20, 8.0, 18), 6: (8.5, 28, 11, 25), 8: (17, 56, 22, 50)},
}


@pytest.mark.parametrize("key", list(HAND))
def test_iso1328_tolerances_of_the_thesis_gears(key):
    stage, gear = key
    for grade, want in HAND[key].items():
        t = gear_tolerances(GB.stages[stage - 1], gear, grade)
        assert (t["f_pT"], t["F_pT"], t["F_aT"], t["F_rT"]) == want, (key, grade, t)


def test_iso1328_rounding_and_range():
    t = gj.iso1328_tolerances(1.25, 81.369, 25.0, 6, rounded=False)
    assert t["f_pT"] == pytest.approx((0.001 * 81.369 + 0.4 * 1.25 + 5) * 2**0.5)
    assert t["F_rT"] == pytest.approx(0.9 * t["F_pT"])
    with pytest.raises(ValueError, match="quality grade = 12"):
        gj.iso1328_tolerances(1.25, 81.4, 25.0, 12)
    with pytest.raises(ValueError, match="normal module = 0.1 mm"):
        gj.iso1328_tolerances(0.1, 81.4, 25.0, 6)


@pytest.mark.parametrize("stage,gear", [(1, "pinion"), (2, "gear")])
def test_grade_draw_lies_within_the_tolerances(stage, gear):
    st = GB.stages[stage - 1]
    raw = gj.iso1328_tolerances(float(st.m_n) * 1e3, 2e3 * float(st.geometry().r_p if gear == "pinion" else
                                                                  st.geometry().r_g), float(st.b) * 1e3, 6,
                                rounded=False)
    for seed in range(5):
        e = draw_gear_errors(st, gear, 6, seed, stage - 1)
        fp = np.asarray(e.pitch) / UM
        F = np.cumsum(fp - fp.mean())
        assert np.all(np.abs(fp) <= raw["f_pT"] + 1e-9) and F.max() - F.min() <= raw["F_pT"] + 1e-9
        assert 0.25 * raw["F_rT"] <= float(e.runout) / UM <= 0.5 * raw["F_rT"] + 1e-12
        assert np.all(np.abs(np.asarray(e.profile_slope)) / UM <= raw["f_HaT"] + 1e-9)
    # the same stream at another grade is the same pattern scaled by sqrt(2) per grade
    e6, e8 = draw_gear_errors(st, gear, 6, 3, stage - 1), draw_gear_errors(st, gear, 8, 3, stage - 1)
    np.testing.assert_allclose(np.asarray(e8.pitch), 2.0 * np.asarray(e6.pitch), rtol=1e-12)


def test_contact_law_closed_form_against_quadrature():
    eps = 0.05 * UM
    assert float(smooth_ramp(3 * eps, eps)) == 3 * eps and float(smooth_ramp(-2 * eps, eps)) == 0.0
    x = np.linspace(-1.0, 1.0, 200001) * 3 * eps  # C1 at the band edges
    h = np.asarray(smooth_ramp(jnp.asarray(x), eps))
    assert np.max(np.abs(np.diff(np.diff(h)))) < 1e-3 * np.max(np.abs(np.diff(h)))
    rng = np.random.default_rng(1)
    for lo, hi in rng.uniform(-3 * eps, 3 * eps, (20, 2)):
        u = np.linspace(0.0, 1.0, 40001)
        d = lo + (hi - lo) * u
        mh, mdh = segment_means(jnp.asarray(lo), jnp.asarray(hi), eps)
        assert float(mh) == pytest.approx(np.trapezoid(np.asarray(smooth_ramp(jnp.asarray(d), eps)), u), rel=1e-6,
                                          abs=1e-9 * eps)
        dh = np.asarray(jax.vmap(jax.grad(lambda y: smooth_ramp(y, eps)))(jnp.asarray(d)))
        assert float(mdh) == pytest.approx(np.trapezoid(dh, u), rel=1e-5, abs=1e-7)
    # loaded segments are exact; equal ends take the midpoint, with finite gradients
    assert tuple(map(float, segment_means(jnp.asarray(2e-6), jnp.asarray(5e-6), eps))) == (0.5 * (2e-6 + 5e-6), 1.0)
    g = jax.grad(lambda a: segment_means(a, a, eps)[0])(jnp.asarray(0.3 * eps))
    assert np.isfinite(float(g)) and 0 < float(g) < 1


def _all_gears(gb, make):
    for j in (1, 2):
        st = gb.stages[j - 1]
        for gear, z in (("pinion", st.z_p), ("gear", st.z_g)):
            gb = with_gear_errors(gb, j, gear, make(z))
    return gb


@pytest.mark.parametrize("friction", [gj.XuKahramanEHL(), gj.XuKahramanEHL(n_nodes=10)], ids=["gauss", "nodes"])
def test_fused_and_by_stage_forms_agree_with_errors(friction):
    """Runout, pitch, profile and lead slopes, per-tooth wear and a tooth breakage on one
    gearbox: the fused equations of motion equal the per-stage ones to rounding, in partial
    contact loss too (grade-8 errors exceed the static deflection), with the Gauss rule per
    segment and with the friction integrand's series of each pair (`n_nodes`; measured
    2.2e-15). The fused form finds each pair's deviations in a table over the stage's
    hunting period (lcm(z_p, z_g) mesh periods), the per-stage form from the two teeth's
    indices (`faults.tooth_in_mesh`), so they are also compared at times beyond two hunting
    periods of both stages (about 1.9 s each here)."""
    gb = gj.with_manufacturing_errors(eqx.tree_at(lambda g: g.friction, GB, friction), 8, 1)
    gb = gj.with_wear(gb, 0.04, 1, "pinion", tooth_variation=0.4, seed=2)
    gb = gj.with_wear(gb, 0.03, 2, "gear", tooth_variation=0.3, seed=3)
    gb = gj.with_breakage(gb, gj.ToothBreakage(0.3, "triangular", "gear", 5), stage=2)
    m = D.build_model(gb, OP)
    y0 = D.initial_state(D.build_model(GB, OP))
    q, v = y0[:18], y0[18:36]
    share = []
    hunting = [math.lcm(s.z_p, s.z_g) * 2 * np.pi / (float(m.omega_nom[ip]) * s.z_p)  # s
               for s, ip in zip(gb.stages, (D.ROT["p1"], D.ROT["p2"]))]
    late = 0.0137 + np.linspace(0.0, 2.2 * max(hunting), 12)
    for t in np.concatenate([np.linspace(0.0, 0.04, 23), late]):
        f1 = D.generalized_forces(m, t, q, v, 0.0)
        f2 = D.generalized_forces_by_stage(m, t, q, v, 0.0)
        assert float(jnp.max(jnp.abs(f1 - f2)) / jnp.max(jnp.abs(f1))) < 1e-11
        share.append(np.asarray(D.contact_share(m, t, q, v)))
    share = np.array(share)
    assert np.all(share <= 1 + 1e-12) and np.all(share >= 0) and share.min() < 0.99  # pairs do separate


def test_teeth_and_runout_held_for_a_step_give_the_forces_found_at_each_stage():
    """`Model.for_step` (what `RK4Unrolled` holds for the four stages of a step: each
    pair's teeth, found where the pair is mid-way out of contact, and the runout's sines
    and cosines at the step's start, turned by `_turn`) gives the forces of the teeth and
    the runout found afresh, at the step's middle and end, for 2000 steps of 5 us that
    include pairs changing teeth within the step (counted, so the test sees them), on a
    grade-8 gearbox with a broken tooth, and with per-tooth wear. Unworn teeth enter
    contact where their slot's count of periods changes: a held count that changed there
    would give a pair entering contact within the step no force."""
    gb = gj.with_manufacturing_errors(GB, 8, 1)
    gb = gj.with_breakage(gb, gj.ToothBreakage(0.3, "triangular", "gear", 5), stage=2)
    worn = gj.with_wear(gb, 0.04, 1, "pinion", tooth_variation=0.4, seed=2)
    worn = gj.with_wear(worn, 0.03, 2, "gear", tooth_variation=0.3, seed=3)
    y0 = D.initial_state(D.build_model(GB, OP))
    h = 5e-6
    t0 = np.arange(2000) * h + 0.0031
    for box in (gb, worn):
        _check_held_step(D.build_model(box, OP), y0, h, t0)
    d = np.linspace(-0.1, 0.1, 401)
    for a0 in (0.0, 1.0, 2.5, -4.0):
        s, c = D._turn(jnp.sin(a0), jnp.cos(a0), jnp.asarray(d))
        assert float(jnp.max(jnp.abs(s - np.sin(a0 + d)))) < 5e-15
        assert float(jnp.max(jnp.abs(c - np.cos(a0 + d)))) < 5e-15


def _check_held_step(m, y0, h, t0):
    q, v = y0[:18], y0[18:36]

    @jax.jit
    def worst(t0):
        def one(t):
            held = m.for_step(t, y0)
            assert held.step is not None
            out = []
            for c in (0.5, 1.0):
                f = D.generalized_forces(m, t + c * h, q, v, 0.0)
                g = D.generalized_forces(held, t + c * h, q, v, 0.0)
                out.append(jnp.max(jnp.abs(f - g)) / jnp.max(jnp.abs(f)))
            return jnp.max(jnp.stack(out))
        return jax.vmap(one)(t0)

    err = float(jnp.max(worst(jnp.asarray(t0))))
    L = m.layout
    _, _, stage = D._pair_stage(m.gearbox)

    def periods(t):  # periods each pair slot has passed, counted from the start of its contact
        s = np.asarray(L.r_bp) * (np.asarray(L.omega_p) * t + np.asarray(q[D._IP]))
        return np.floor((s[stage] + np.asarray(L.offset)) / np.asarray(L.period))

    changes = sum(int(np.sum(periods(t + h) != periods(t))) for t in t0)
    print(f"held step: worst {err:.2e}, {changes} changes of teeth within a step")
    assert err < 1e-13
    assert changes >= 10, changes


def test_friction_series_of_each_pair_equal_the_stage_series_without_errors():
    """With every error zero each pair of a stage carries the stage's load per length, so
    the friction integrand's series of each pair (the pair-by-pair path, `n_nodes`) equal
    the stage's series (the exact gears' path): the same generalised forces to rounding,
    at states off the equilibrium (translations and speeds perturbed)."""
    fr = gj.XuKahramanEHL(n_nodes=10)
    exact = eqx.tree_at(lambda g: g.friction, GB, fr)
    zeros = _all_gears(exact, lambda z: GearErrors(z=z))
    assert D.uses_errors(zeros) and not D.uses_errors(exact)
    m0, m1 = D.build_model(exact, OP), D.build_model(zeros, OP)
    y0 = D.initial_state(m0)
    rng = np.random.default_rng(4)
    worst = 0.0
    for t in np.linspace(0.0, 0.01, 7):
        q = y0[:18] + rng.normal(size=18) * np.r_[np.full(6, 1e-5), np.full(12, 1e-7)]
        v = y0[18:36] + rng.normal(size=18) * np.r_[np.full(6, 0.1), np.full(12, 1e-4)]
        f0, f1 = D.generalized_forces(m0, t, q, v, 0.0), D.generalized_forces(m1, t, q, v, 0.0)
        worst = max(worst, float(jnp.max(jnp.abs(f1 - f0)) / jnp.max(jnp.abs(f0))))
    assert worst < 1e-12, worst


def test_exact_gears_give_the_model_without_errors():
    """Zero errors on every gear (the pair-by-pair path) and exact gears with the linear
    mesh law (the model before contact loss) give the same simulation to 1e-12: the states
    q relative to their size (measured 9.7e-16), the accelerations as forces relative to
    the mesh force (m a / F, measured 4.1e-14). The accelerations themselves agree to 3.8e-12
    of their own size: they are the small sum of mesh, bearing and inertia forces a hundred
    times larger, which the two compiled graphs add in different orders."""
    kw = dict(duration=0.02, settle=0.01)
    linear = eqx.tree_at(lambda g: g.mesh_stiffness, GB, gj.ContactLineStiffness(contact_loss=False))
    r0 = gj.simulate(linear, OP, **kw)
    zeros = _all_gears(GB, lambda z: GearErrors(z=z))
    assert D.uses_errors(zeros) and not D.uses_errors(GB)
    r1 = gj.simulate(zeros, OP, **kw)
    assert float(jnp.max(jnp.abs(r1.q - r0.q)) / jnp.max(jnp.abs(r0.q))) < 1e-12
    m = D.build_model(GB, OP)
    F = float(D.stage_state(m, 0, 0.0, D.initial_state(m)[:18], jnp.zeros(18)).force)  # stage-1 mesh force (N)
    mass = np.asarray(m.mass[6:])
    assert float(jnp.max(jnp.abs(r1.acceleration - r0.acceleration) * mass)) / F < 1e-12
    share = gj.contact_summary(zeros, OP, r1)
    assert np.all(share["time_fraction"] == 0) and np.all(share["max_share_lost"] < 1e-12)


def _te(resp, gb, j=0):
    """Mesh deflection along the line of action of stage j (m) from the response."""
    s, g = gb.stages[j], gb.stages[j].geometry()
    q = np.asarray(resp.q)
    ip, ig, bp, bg = (1, 2, 6, 9) if j == 0 else (3, 4, 12, 15)
    return (float(g.r_bp) * q[:, ip] - float(g.r_bg) * q[:, ig] + q[:, bp + 1] - q[:, bg + 1]
            + s.hand * np.tan(float(g.beta_b)) * (q[:, bp + 2] - q[:, bg + 2]))


QS_RPM = 300.0  # quasi-static: shaft order 5 Hz below every mode; 1x f_m1 290 Hz below all but the first (84.7 Hz, the load on its coupling)
QS_OP = gj.OperatingPoint.from_human(QS_RPM, 1000.0, 60.0)  # static deflection above the 10 um errors
QS_GB = eqx.tree_at(lambda g: g.friction, GB, gj.NoFriction())


@pytest.mark.slow
def test_runout_shows_in_the_quasi_static_transmission_error():
    """Runout e cos(theta + psi) of pinion 1 at 300 rpm: the mesh force is constant, so the
    deflection the bodies show along the line of action is -e cos(theta + psi) at the
    pinion's shaft order. Measured: amplitude 5.0001 um of 5, phase 0.5 deg behind."""
    fr = QS_RPM / 60
    z = GB.stages[0].z_p
    for psi in (0.0, 1.0):
        gb = with_gear_errors(QS_GB, 1, "pinion", GearErrors(5 * UM, psi, z=z))
        r = gj.simulate(gb, QS_OP, duration=4 / fr, settle=0.2, dt=1e-5)
        x = _te(r, gb)
        c = complex(frame_dtft(x, r.fs, np.array([fr]), nperseg=len(x))[0, 0])
        expected = -5 * UM * np.exp(1j * (psi + 2 * np.pi * fr * float(r.t[0])))
        assert abs(c) / (5 * UM) == pytest.approx(1.0, abs=0.02)
        assert abs(np.angle(c / expected, deg=True)) < 3.0


@pytest.mark.slow
def test_runout_sidebands_grow_linearly_and_turn_with_the_phase():
    """Stage-1 mesh-force sidebands f_m1 +- f_r1 at the thesis point (friction off, so the
    model is linear in the runout below contact loss): the complex change from the exact
    gearbox grows as 1 : 2 : 4 with 1, 2, 4 um (measured within 1.1 %); a phase step psi
    turns the upper sideband by +psi and the lower by -psi (modulation by e cos(theta +
    psi); measured 55.8 and 57.2 deg for 57.3)."""
    gb0 = eqx.tree_at(lambda g: g.friction, GB, gj.NoFriction())
    z = GB.stages[0].z_p
    out = {}
    for e, psi in ((0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (4.0, 0.0), (2.0, 1.0)):
        gb = with_gear_errors(gb0, 1, "pinion", GearErrors(e * UM, psi, z=z))
        r = gj.simulate(gb, OP, duration=0.2, settle=0.05)
        m = D.build_model(gb, OP)
        F = jax.jit(jax.vmap(lambda t, q, v: D.stage_state(m, 0, t, q, v).force))(r.t, r.q, r.v)
        fm, fr = float(r.mesh_frequency[0]), float(r.shaft_frequency[0])
        out[e, psi] = np.asarray(frame_dtft(F, r.fs, np.array([fm - fr, fm + fr]), nperseg=len(r.t))[0])
    d1 = out[1.0, 0.0] - out[0.0, 0.0]
    for e in (2.0, 4.0):
        np.testing.assert_allclose(np.abs(out[e, 0.0] - out[0.0, 0.0]) / np.abs(d1), e, rtol=0.02)
    turn = np.angle((out[2.0, 1.0] - out[0.0, 0.0]) / (out[2.0, 0.0] - out[0.0, 0.0]), deg=True)
    np.testing.assert_allclose(turn, [-np.degrees(1.0), np.degrees(1.0)], atol=2.0)


@pytest.mark.slow
def test_one_displaced_tooth_in_the_synchronous_average():
    """Tooth k = 10 of pinion 1 stands 10 um proud (single pitch deviations +10 um at k and
    -10 um at k + 1), 300 rpm, quasi-static.

    Derivation. With a constant mesh force F, `F = k_l sum_i L_i (lambda + e_i)`, so the
    deflection is `lambda = F / K - sum_i L_i e_i / L_sum`: the displaced tooth subtracts
    `e L_k(s) / L_sum(s)` while it is in mesh, `e = cos(alpha_t) 10 um` along the line of
    action. Its contact length L_k(s) over the pinion's roll s is the convolution of a
    window of the active length L_CD with one of B = b tan(beta_b) (height 1/sin(beta_b)),
    and with L_sum ~ its mean `L_CD b / (p_bt cos(beta_b))` the Fourier series over a
    revolution (period z p_bt) has the amplitudes
    `A_n = (2 e / z) |sinc(n eps_a / z) sinc(n eps_b / z)|` (normalised sinc) at shaft
    order n, and the event is centred where the tooth's pair is mid-contact,
    `theta_k = (k p_bt + (L_CD + B)/2 - phase) / r_bp`. Measured: orders 1-7 within 0.39 %,
    the event 0.014 rad (an eighth of a tooth pitch) after theta_k."""
    st = GB.stages[0]
    g, z, k = st.geometry(), st.z_p, 10
    pitch = np.zeros(z)
    pitch[k], pitch[k + 1] = 10 * UM, -10 * UM
    gb = with_gear_errors(QS_GB, 1, "pinion", GearErrors(pitch=pitch))
    fr = QS_RPM / 60
    r = gj.simulate(gb, QS_OP, duration=4 / fr, settle=0.2, dt=1e-5)
    s = gj.tsa(_te(r, gb), np.asarray(r.shaft_angle[:, 1]))
    x = np.asarray(s.average) - np.mean(np.asarray(s.average))
    n = x.size
    c = np.fft.rfft(x) / n * 2
    e = np.cos(float(g.alpha_t)) * 10 * UM
    orders = np.arange(1, 8)
    hand = 2 * e / z * np.abs(np.sinc(orders * float(g.eps_a) / z) * np.sinc(orders * float(g.eps_b) / z))
    np.testing.assert_allclose(np.abs(c[orders]), hand, rtol=0.05)
    low = np.fft.rfft(x)
    low[z // 2:] = 0  # below the mesh order: the event itself
    lp = np.fft.irfft(low, n)
    event = lp < 0.5 * lp.min()
    assert np.count_nonzero(np.diff(event.astype(int)) == 1) + event[0] * (not event[-1]) == 1  # one event
    theta_k = (k * float(g.p_bt) + (float(g.L_CD) + float(g.B)) / 2 - float(st.mesh_phase)) / float(g.r_bp)
    miss = (np.argmin(lp) / n * 2 * np.pi - theta_k + np.pi) % (2 * np.pi) - np.pi
    assert abs(miss) < 0.5 * 2 * np.pi / z  # within half a tooth pitch


@pytest.mark.slow
def test_sideband_gradients_match_central_differences():
    """`jax.jacfwd` of stage-2 sideband amplitudes (sensor, f_m2 +- f_r2) with respect to the
    runout amplitude and phase of pinion 2 and one pitch deviation, against central
    differences (friction on, errors of grade-6 size)."""
    st = GB.stages[1]
    base = draw_gear_errors(st, "pinion", 6, 0, 1)
    kw = dict(duration=0.08, settle=0.02)

    def lines(x, adjoint="auto"):
        e, psi, p = x
        pitch = base.pitch.at[4].add(p * UM)
        gb = with_gear_errors(GB, 2, "pinion", GearErrors(e * UM, psi, pitch=pitch))
        r = gj.simulate(gb, OP, adjoint=adjoint, **kw)
        fm, fr = r.mesh_frequency[1], r.shaft_frequency[1]
        return jnp.abs(frame_dtft(r.sensor, r.fs, jnp.stack([fm - fr, fm + fr, 2 * fm + fr]), nperseg=r.t.size)[0])

    x0 = jnp.array([5.0, 0.7, 2.0])
    J = np.asarray(jax.jacfwd(lambda x: lines(x, "forward"))(x0))
    h = np.array([1e-3, 1e-4, 1e-3])
    for i in range(3):
        dx = jnp.zeros(3).at[i].set(h[i])
        fd = (np.asarray(lines(x0 + dx)) - np.asarray(lines(x0 - dx))) / (2 * h[i])
        np.testing.assert_allclose(J[:, i], fd, rtol=0.01, atol=1e-3 * np.max(np.abs(fd)))


def test_jit_vmap_and_grad_of_the_forces_with_errors():
    st = GB.stages[0]
    y0 = D.initial_state(D.build_model(GB, OP))
    q, v = y0[:18], y0[18:36]

    def forces(e, psi, t):
        gb = with_gear_errors(GB, 1, "pinion", GearErrors(e, psi, z=st.z_p))
        return D.generalized_forces(D.build_model(gb, OP), t, q, v, 0.0)

    es = jnp.array([1.0, 3.0, 8.0]) * UM
    batched = jax.vmap(forces, in_axes=(0, None, None))(es, 0.4, 1e-3)
    looped = jnp.stack([forces(e, 0.4, 1e-3) for e in es])
    np.testing.assert_allclose(batched, looped, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(jax.jit(forces)(3 * UM, 0.4, 1e-3), forces(3 * UM, 0.4, 1e-3), rtol=1e-12, atol=1e-9)
    # d(pinion-1 torque)/d(runout) against central differences, in and out of contact loss
    for e in (1.0, 8.0):
        g = float(jax.grad(lambda x: forces(x * UM, 0.4, 1e-3)[1])(e))
        fd = float((forces((e + 1e-4) * UM, 0.4, 1e-3)[1] - forces((e - 1e-4) * UM, 0.4, 1e-3)[1]) / 2e-4)
        assert g == pytest.approx(fd, rel=1e-5)


def test_wear_variation_keeps_the_mean_and_is_differentiable():
    gb = gj.with_wear(GB, 0.05, 1, "pinion", tooth_variation=0.3, seed=4)
    f = np.asarray(gb.stages[0].errors_p.wear_factors())
    assert f.mean() == pytest.approx(1.0, abs=1e-12) and 0.2 < f.std() < 0.4 and f.min() > 0
    assert gj.with_wear(GB, 0.05, 1, "pinion").stages[0].errors_p is None  # uniform: no errors added

    def mean_depth_spread(c):
        g = gj.with_wear(GB, 0.05, 1, "pinion", tooth_variation=c, seed=4)
        return jnp.std(g.stages[0].errors_p.wear_factors())

    d = float(jax.grad(mean_depth_spread)(0.3))
    fd = float((mean_depth_spread(0.3 + 1e-6) - mean_depth_spread(0.3 - 1e-6)) / 2e-6)
    assert d == pytest.approx(fd, rel=1e-6) and d > 0
    with pytest.raises(ValueError, match="most worn tooth"):
        gj.with_wear(GB, 0.6, 1, "pinion", tooth_variation=1.5, seed=0)


def test_input_errors_name_the_value():
    with pytest.raises(ValueError, match="profile_slope has 4 values: the gear has z = 3 teeth"):
        GearErrors(pitch=[0.0, 0.0, 0.0], profile_slope=[0.0] * 4)
    with pytest.raises(ValueError, match="runout"):
        GearErrors(-1e-6, z=10)
    with pytest.raises(ValueError, match="pinion errors have 10 teeth: the pinion has z = 58"):
        with_gear_errors(GB, 1, "pinion", GearErrors(z=10))
    base = read_gearbox_file()
    with pytest.raises(GearboxFileError, match=r"pitch_deviation_pinion_um has 3 values: the pinion has 58 teeth"):
        gearbox_from_dict(set_values(base, {"pitch_deviation_pinion_um_1": [1.0, 2.0, 3.0]}))
    with pytest.raises(GearboxFileError, match="quality_grade"):
        gearbox_from_dict(set_values(base, {"quality_grade": 12}))
    with pytest.raises(GearboxFileError, match="runout_pinion_um"):
        gearbox_from_dict(set_values(base, {"runout_pinion_um_1": -2.0}))


def test_file_keys_and_command_line_flags():
    base = read_gearbox_file()
    gb, _ = gearbox_from_dict(set_values(base, {"quality_grade": 6, "error_seed": 3, "runout_gear_um_2": 7.0}))
    ref = gj.with_manufacturing_errors(GB, 6, 3)
    for j in range(2):  # the draw of the file is the function's, with the explicit runout over it
        for a, b in ((gb.stages[j].errors_p, ref.stages[j].errors_p), (gb.stages[j].errors_g, ref.stages[j].errors_g)):
            np.testing.assert_allclose(np.asarray(a.pitch), np.asarray(b.pitch), rtol=1e-12)
    assert float(gb.stages[1].errors_g.runout) == pytest.approx(7 * UM)
    assert float(gb.stages[0].errors_g.runout) == pytest.approx(float(ref.stages[0].errors_g.runout))
    args = argparse.Namespace(command="simulate", config=None, set=None, quality_grade=6, error_seed=3,
                              speed_rpm=None, load_nm=None, oil_temp_c=None)
    gb_cli, _ = _load(args)
    np.testing.assert_allclose(np.asarray(gb_cli.stages[1].errors_p.pitch), np.asarray(ref.stages[1].errors_p.pitch))
    assert gj.parameters.get("runout_phase_pinion_deg_2").value(gb_cli, _) == pytest.approx(
        np.degrees(float(ref.stages[1].errors_p.runout_phase)))


def test_per_tooth_values_by_name_with_priors():
    """One tooth's pitch deviation is a parameter by name (`pitch_deviation_pinion_um_2[3]`):
    it sets that element only, reads back, is traced and fitted with the grade's Gaussian
    prior, which also fixes the mean the model cannot see."""
    from gearjax.files.targets import targets_from_rows
    from gearjax.workflows.calibrate import Problem

    p = gj.parameters.get("pitch_deviation_pinion_um_2[3]")
    assert p.fittable and p.unit == "um"
    gb, op = p.apply(GB, OP, 4.0)
    np.testing.assert_allclose(np.asarray(gb.stages[1].errors_p.pitch) / UM, np.eye(13)[3] * 4.0, atol=1e-12)
    assert float(p.value(gb, op)) == pytest.approx(4.0)
    assert "pitch" in gb.stages[1].errors_p.terms
    names = gj.tooth_names(GB, "pitch_deviation", 2, "pinion")
    assert len(names) == 13 and names[3] == p.name
    priors = gj.tooth_priors(GB, "pitch_deviation", 2, "pinion", 6)
    assert priors[names[0]] == (0.0, pytest.approx(8.0 / 3))  # f_pT = 8.0 um at grade 6
    rows = [{"speed_rpm": 1485.0, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": 2, "harmonic": 1, "sideband": sb,
             "amplitude": 1.0} for sb in (-1, 0, 1)]
    prob = Problem(GB, targets_from_rows(rows, "t"), names, priors=priors)
    assert prob.names == tuple(names)
    with pytest.raises(ValueError, match="adds leaves to this gearbox"):
        gj.parameters.filter_spec(GB, OP, [names[5]])  # exact gears have no pitch leaf to partition
    spec = gj.parameters.filter_spec(gj.with_manufacturing_errors(GB, 6, 0), OP, [names[5]])
    on = [jax.tree_util.keystr(k) for k, v in jax.tree_util.tree_flatten_with_path(spec)[0] if v]
    assert len(on) == 1 and "errors_p" in on[0] and "pitch" in on[0]
    d = jax.grad(lambda v: gj.parameters.get(names[5]).apply(GB, OP, v)[0].stages[1].errors_p.flank_position(0.3)[5])(1.0)
    # flank k = cos(a) (F_k - mean F), F_k = sum_{j<=k} (f_j - mean f): d/d f_5 of flank 5 is
    # cos(a) ((1 - 6/13) - 1/13) = cos(a) 6/13 (the closure and the mean over the teeth)
    assert float(d) == pytest.approx(np.cos(0.3) * 6 / 13 * UM, rel=1e-12)
    with pytest.raises(ValueError, match="tooth 13 does not exist"):
        gj.parameters.get("pitch_deviation_pinion_um_2[13]").apply(GB, OP, 1.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        gj.parameters.get("pitch_deviation_pinion_um_3[1]")


def test_friction_series_of_each_pair_derivatives_equal_finite_differences():
    """The friction integrand's series of each pair (`n_nodes`, manufacturing errors): JAX's
    derivative of both stages' friction force in the runout of pinion 1 and in a pitch
    deviation of one of its teeth (through each pair's load per length), under `grad`,
    against central differences; both derivatives are non-zero."""
    z = GB.stages[0].z_p
    base = eqx.tree_at(lambda g: g.friction, GB, gj.XuKahramanEHL(n_nodes=10))
    m0 = D.build_model(base, OP)
    y0 = D.initial_state(m0)
    t = 0.0123
    k = 3  # tooth 3: its pitch deviation moves it and, through the cumulative deviation, the teeth after it

    def ff(theta):
        e = GearErrors(runout=theta[0], pitch=jnp.zeros(z).at[k].set(theta[1]), z=z)
        m = D.build_model(with_gear_errors(base, 1, "pinion", e), OP)
        return sum(D.stage_state(m, j, t, y0[:18], y0[18:36]).friction_force for j in range(2))

    x = jnp.array([3 * UM, 2 * UM])
    gr = np.asarray(jax.jit(jax.grad(ff))(x))
    assert np.all(np.abs(gr) > 0), gr
    f = jax.jit(ff)
    for i, h in enumerate((1e-8, 1e-8)):
        e = np.zeros(2)
        e[i] = h
        fd = (float(f(x + e)) - float(f(x - e))) / (2 * h)
        assert gr[i] == pytest.approx(fd, rel=1e-4), (i, gr[i], fd)


def test_mean_slope_deviations_by_name():
    """`profile_slope_mean_pinion_um_2` and `lead_slope_mean_gear_um_2` set the mean over the
    teeth and keep each tooth's departure from it; a slope common to every tooth repeats
    with the mesh (the stage-2 mesh force at a fixed state is the same at t and t + T_m2)
    and changes the mesh force, a slope that varies from tooth to tooth does not repeat;
    the means are gearbox-file keys that read back; the derivative of the mesh force with
    respect to a mean equals central differences."""
    graded = gj.with_manufacturing_errors(GB, 6, 0)
    prof, lead = gj.parameters.get("profile_slope_mean_pinion_um_2"), gj.parameters.get("lead_slope_mean_gear_um_2")
    assert prof.fittable and lead.fittable and prof.unit == "um"
    gb, op = prof.apply(graded, OP, 3.0)
    a, b = np.asarray(gb.stages[1].errors_p.profile_slope), np.asarray(graded.stages[1].errors_p.profile_slope)
    assert a.mean() / UM == pytest.approx(3.0, rel=1e-12) and float(prof.value(gb, op)) == pytest.approx(3.0)
    np.testing.assert_allclose((a - a.mean()) / UM, (b - b.mean()) / UM, atol=1e-9)  # departures kept
    np.testing.assert_allclose(np.asarray(gb.stages[1].errors_g.lead_slope), np.asarray(
        graded.stages[1].errors_g.lead_slope), rtol=0, atol=0)  # the other gear untouched

    m0 = D.build_model(GB, OP)
    q, v = D.initial_state(m0)[:18], jnp.zeros(18)
    T = 2 * np.pi / (float(m0.omega_nom[D.ROT["p2"]]) * GB.stages[1].z_p)

    def force(gb, t):
        return float(D.stage_state(D.build_model(gb, OP), 1, t, q, v).force)

    common, _ = lead.apply(prof.apply(GB, OP, 3.0)[0], OP, -2.0)
    varied = with_gear_errors(GB, 2, "pinion", GearErrors(profile_slope=np.linspace(-3, 3, 13) * UM))
    ts = np.linspace(0, T, 7)[:-1] + 1e-4
    f0 = np.array([force(GB, t) for t in ts])
    f1 = np.array([[force(common, t), force(common, t + 5 * T)] for t in ts])
    f2 = np.array([[force(varied, t), force(varied, t + 5 * T)] for t in ts])
    scale = np.max(np.abs(f0))
    assert np.max(np.abs(f1[:, 1] - f1[:, 0])) < 1e-9 * scale  # mesh-periodic
    assert np.max(np.abs(f1[:, 0] - f0)) > 1e-2 * scale  # and an excitation of the mesh
    assert np.max(np.abs(f2[:, 1] - f2[:, 0])) > 1e-2 * scale  # per-tooth: not mesh-periodic

    data = set_values(read_gearbox_file(), {"quality_grade_2": 6, "profile_slope_mean_pinion_um_2": 3.0,
                                            "lead_slope_mean_gear_um_2": -2.0})
    gf, of = gearbox_from_dict(data)
    assert float(prof.value(gf, of)) == pytest.approx(3.0) and float(lead.value(gf, of)) == pytest.approx(-2.0)
    np.testing.assert_allclose(np.asarray(gf.stages[1].errors_p.profile_slope), a, atol=1e-18)

    def f_of(x):
        g, _ = prof.apply(graded, OP, x)
        return D.stage_state(D.build_model(g, OP), 1, ts[2], q, v).force

    d = float(jax.grad(f_of)(3.0))
    fd = float((f_of(3.0 + 1e-3) - f_of(3.0 - 1e-3)) / 2e-3)
    assert d == pytest.approx(fd, rel=1e-6) and abs(d) > 0
