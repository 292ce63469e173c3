"""Tooth faults (wear on either gear, breakage), friction-model comparison, linear modal
analysis, and the thesis trends (docs/model/validation.md) as the corrected model gives them."""

import json
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax.cli import main
from gearjax.model.contact import contact_line_lengths, mean_contact_length, pair_positions
from gearjax.model.dynamics import friction_model, mean_friction_coefficient
from gearjax.model.faults import (
    MODES,
    ToothBreakage,
    breakage_keep,
    effective_roughness,
    mesh_stiffness_curve,
    stiffness_harmonic,
    tooth_in_mesh,
    with_breakage,
    with_wear,
)
from gearjax.model.modal import frf, linearize, modes


def brute_force_kept_length(DL, geom, br, n=20_000):
    """Sample a pair's contact line along the face width and count the points that are in
    the active zone and outside the broken region (module docstring of gearjax.model.faults)."""
    zeta = (np.arange(n) + 0.5) / n
    u = DL - zeta * geom.B
    eta = u / geom.L_CD if br.gear == "pinion" else 1.0 - u / geom.L_CD
    s = br.severity
    removed = {"rectangular": zeta < s, "triangular": zeta < s * eta, "slice": eta > 1 - s}[br.mode]
    ok = (u >= 0) & (u <= geom.L_CD) & ~removed
    return ok.mean() * geom.B / np.sin(geom.beta_b)  # face width fraction x contact-line length


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("gear", ["pinion", "gear"])
def test_broken_contact_line_equals_brute_force(thesis, mode, gear):
    gb, _ = thesis
    for st in gb.stages:  # stage 1: B > L_CD, stage 2: B < L_CD
        g = st.geometry()
        DL = jnp.linspace(0.0, float(g.L_CD + g.B), 41)
        for sev in (0.2, 0.4, 0.75):
            br = ToothBreakage(sev, mode, gear)
            keep = breakage_keep(br, DL, g, jnp.ones(DL.shape, bool))
            L = np.asarray(contact_line_lengths(DL, g, 0.0, False, st.b, 0.0, keep))
            ref = np.array([brute_force_kept_length(float(d), g, br) for d in DL])
            np.testing.assert_allclose(L, ref, atol=2e-4 * float(g.B / jnp.sin(g.beta_b)), err_msg=f"{mode} {gear} {sev}")


@pytest.mark.parametrize("mode,area", [("rectangular", 1.0), ("triangular", 0.5), ("slice", 1.0)])
def test_breakage_enters_once_per_revolution_and_removes_its_area(thesis, mode, area):
    gb, _ = thesis
    st = gb.stages[0]
    _, _, healthy = mesh_stiffness_curve(st, 32, revolutions=2.0)
    broken = with_breakage(gb, ToothBreakage(0.4, mode), 1).stages[0]
    _, pair, total = (np.asarray(v) for v in mesh_stiffness_curve(broken, 32, revolutions=2.0))
    n = total.size // 2
    np.testing.assert_allclose(total[:n], total[n:], rtol=1e-12)  # periodic in the revolution
    lost = np.asarray(healthy) - total
    assert np.all(lost >= -1e-6)
    # only while the broken tooth is in mesh: (L_CD + B)/p_bt = 4.56 of the 58 mesh periods
    frac_affected = np.mean(lost[:n] > 1e-6 * float(np.max(healthy)))
    assert 0 < frac_affected < 5.0 / st.z_p
    # the mean loss over a revolution is the removed flank-area fraction over z
    rel = (np.mean(healthy) - np.mean(total)) / np.mean(healthy)
    assert rel == pytest.approx(area * 0.4 / st.z_p, rel=2e-3)


def test_tooth_sequence_advances_one_tooth_per_mesh_period():
    p_bt, n, z = 1.0, 3, 7
    seen = [set(np.asarray(tooth_in_mesh(s, p_bt, n, 0.0, z)).tolist()) for s in np.arange(0.05, 7.0, 1.0)]
    entering = [int(tooth_in_mesh(s, p_bt, n, 0.0, z)[int(np.argmin(pair_positions(s, p_bt, n)))]) for s in
                np.arange(0.05, 14.0, 1.0)]
    assert entering == [k % z for k in range(14)]  # the tooth at the start of the path: 0, 1, 2, ...
    assert all(len(s) == n for s in seen)  # n consecutive teeth in mesh


def test_breakage_severity_is_differentiable(thesis):
    gb, _ = thesis

    def mean_k(sev):
        st = with_breakage(gb, ToothBreakage(sev, "triangular"), 1).stages[0]
        return jnp.mean(mesh_stiffness_curve(st, 16)[2])

    g = jax.grad(mean_k)(0.3)
    fd = (mean_k(0.3 + 1e-4) - mean_k(0.3 - 1e-4)) / 2e-4
    assert np.isfinite(float(g)) and float(g) < 0
    assert float(g) == pytest.approx(float(fd), rel=1e-4)


def test_breakage_validation():
    with pytest.raises(ValueError, match="breakage mode = 'chip' is not known"):
        ToothBreakage(0.2, "chip")
    with pytest.raises(ValueError, match="breakage gear = 'wheel'"):
        ToothBreakage(0.2, gear="wheel")
    with pytest.raises(ValueError, match="breakage severity = 1.2 is out of range"):
        ToothBreakage(1.2)
    # a tooth the gear does not have would wrap around to another one
    gb, _ = gj.load_gearbox()
    with pytest.raises(ValueError, match="stage 1.breakage tooth = 99 is not allowed: the pinion has 58 teeth, numbered "
                       "0 to 57"):
        gj.with_breakage(gb, ToothBreakage(0.3, "rectangular", "pinion", 99), stage=1)
    with pytest.raises(ValueError, match="stage 2.breakage tooth = 59 is not allowed: the gear has 59 teeth"):
        gj.with_breakage(gb, ToothBreakage(0.3, "rectangular", "gear", 59), stage=2)


def test_breakage_severity_checked_under_jit(thesis):
    gb, _ = thesis
    st = gb.stages[0]
    g = st.geometry()

    @jax.jit
    def f(sev):
        keep = breakage_keep(ToothBreakage(sev), jnp.array([0.001]), g, jnp.array([True]))
        return keep.alpha

    assert np.isfinite(float(f(0.3)[0]))
    with pytest.raises(Exception, match="breakage severity must be in"):
        jax.block_until_ready(f(1.5))


def test_wear_on_either_gear(thesis):
    gb, _ = thesis
    st = gb.stages[0]
    g = st.geometry()
    r = 0.06
    worn_p = with_wear(gb, r, 1, "pinion").stages[0]
    worn_g = with_wear(gb, r, 1, "gear").stages[0]
    assert float(worn_g.wear_depth_gear) == pytest.approx(r * float(g.L_CD)) and float(worn_g.wear_depth) == 0.0
    # gear wear removes the end of the path instead of the start: the same curve, shifted by delta
    s = jnp.linspace(0.0, 3 * float(g.p_bt), 300)
    d = r * float(g.L_CD)

    def lsum(stage, s_along):
        DL = pair_positions(s_along, g.p_bt, stage.n_pairs)
        return jnp.sum(contact_line_lengths(DL, g, stage.wear_depth, False, stage.b, stage.wear_depth_gear))

    a = jax.vmap(lambda x: lsum(worn_g, x))(s)
    b = jax.vmap(lambda x: lsum(worn_p, x + d))(s)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)
    assert float(mean_contact_length(g, 0.0, st.b, False, d)) == pytest.approx(float(jnp.mean(a)), rel=2e-2)
    with pytest.raises(ValueError, match="wear ratio = 1.2 is out of range"):
        with_wear(gb, 1.2)
    with pytest.raises(ValueError, match="must be below L_CD"):
        with_wear(with_wear(gb, 0.6, 1, "pinion"), 0.5, 1, "gear")


def test_wear_roughens_the_flanks_and_raises_ehl_friction(thesis):
    gb, op = thesis
    st = gb.stages[0]
    worn = with_wear(gb, 0.10)
    assert float(effective_roughness(worn.stages[0], st.geometry())) == pytest.approx(2 * st.roughness)  # gain 10
    mu0 = float(mean_friction_coefficient(gb, op)[1][0])
    mu_worn = float(mean_friction_coefficient(worn, op)[1][0])
    no_gain = eqx.tree_at(lambda g: g.stages[0].roughness_wear_gain, worn, 0.0)
    mu_smooth = float(mean_friction_coefficient(no_gain, op)[1][0])
    assert mu_worn > mu_smooth and mu_worn > mu0  # the roughness rise raises mu
    assert abs(mu_smooth - mu0) / mu0 < abs(mu_worn - mu0) / mu0


def test_constant_friction_is_the_mean_of_ehl(thesis):
    gb, op = thesis
    mu, (m1, m2) = mean_friction_coefficient(gb, op)
    fm = friction_model("constant", gb, op)
    assert isinstance(fm, gj.ConstantFriction) and float(fm.mu) == pytest.approx(float(mu))
    # the EHL peaks are 0.057 (stage 1) and 0.085 (stage 2): the means lie well below and are ordered alike
    assert 0.02 < float(m1) < 0.057 and 0.02 < float(m2) < 0.085 and float(m1) < float(m2)
    assert min(float(m1), float(m2)) < float(mu) < max(float(m1), float(m2))
    assert isinstance(friction_model("none", gb, op), gj.NoFriction)
    with pytest.raises(ValueError, match="friction model = 'dry' is not known"):
        friction_model("dry", gb, op)


# ------------------------------------------------------------------ modal analysis

@pytest.fixture(scope="module")
def linear(thesis):
    gb, op = thesis
    lm = linearize(gb, op)
    return lm, modes(lm)


def test_linear_matrices(linear, thesis):
    lm, md = linear
    assert lm.K.shape == (18, 18)
    np.testing.assert_allclose(lm.K, lm.K.T, atol=1e-9 * np.abs(lm.K).max())
    assert np.all(np.linalg.eigvalsh(lm.K) > 0)  # the PI integral grounds the drive: no rigid-body mode
    s1, s2 = thesis[0].stages
    masses = [float(m) for m in (s1.mass_p, s1.mass_g, s2.mass_p, s2.mass_g)]
    np.testing.assert_allclose(np.diag(lm.M)[6:], np.repeat(masses, 3))
    # mesh vector of stage 1: d lambda / d theta_p1 = r_bp1
    assert lm.mesh_vectors[0, 1] == pytest.approx(float(thesis[0].stages[0].geometry().r_bp))
    # stiffness along the mesh vector is the mean mesh stiffness plus the supports
    g = lm.mesh_vectors[0]
    assert g @ lm.K @ g >= lm.mesh_stiffness[0] * (g @ g) ** 2 * 0.99


def test_modes(linear):
    lm, md = linear
    f = md.frequency_hz
    assert np.all(np.diff(f) >= 0) and f[0] > 0
    assert 80 < f[1] < 90  # the first flexible mode (the load against the drive), 84.7 Hz
    assert 7e3 < f[-1] < 20e3  # the design notes' range of the highest mode, 7-20 kHz (12.6 kHz: docs/model/numerics.md)
    np.testing.assert_allclose(md.shapes.T @ lm.M @ md.shapes, np.eye(18), atol=1e-9)
    np.testing.assert_allclose(md.energy.sum(axis=0), 1.0)
    # the modal (proportional-damping) estimate against the exact damped poles, modes with zeta < 0.1:
    # measured worst case 0.45 % in frequency (the 10.5 kHz mesh mode) and 0.002 in damping ratio
    # (the 3015 Hz one), where mesh and bearing damping are far from proportional; pure bearing
    # modes agree exactly
    poles = md.poles[md.poles.imag > 0]
    for k in np.nonzero(md.damping_ratio < 0.1)[0]:
        p = poles[np.argmin(np.abs(np.abs(poles) - 2 * np.pi * f[k]))]
        assert np.abs(p) / (2 * np.pi) == pytest.approx(f[k], rel=0.025)
        assert -p.real / np.abs(p) == pytest.approx(md.damping_ratio[k], abs=0.02)
    names = [d for d, _ in md.dominant(len(f) - 1)]
    assert names and all(n in gj.DOF_NAMES for n in names)


def test_natural_frequencies_are_those_of_modes_and_differentiable(linear, thesis):
    """`natural_frequencies` (JAX) equals `modes` (NumPy), and `jax.jacfwd` of it with
    respect to the load inertia and one bearing stiffness matches central differences."""
    gb, op = thesis
    _, md = linear
    np.testing.assert_allclose(np.asarray(gj.natural_frequencies(gb, op)), md.frequency_hz, rtol=1e-10)

    def f(x):
        g = eqx.tree_at(lambda g: (g.load_inertia, g.bearings[0].stiffness), gb, (x[0], jnp.full(3, 1.0) * x[1]))
        return gj.natural_frequencies(g, op)[jnp.array([1, 7, 9])]  # 84.7, 2334 and 2842 Hz

    x0 = jnp.array([float(gb.load_inertia), float(gb.bearings[0].stiffness[0])])
    J = np.asarray(jax.jacfwd(jax.jit(f))(x0))
    for k, h in ((0, 1e-4), (1, 1e3)):
        e = np.zeros(2)
        e[k] = h
        fd = (np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())  # FD rounding
    assert J[0, 0] < 0 and J[2, 1] > 0  # a heavier load lowers the drive mode; a stiffer bearing raises its mode


def test_embedded_gearbox_meets_the_thesis_modes():
    """The embedded thesis gearbox (its low-frequency values are the fit of
    calibration/thesis_modes.py, rounded) meets the thesis's modal facts: the first flexible mode at 84.6 Hz +- 2 % and
    modes 8-10 within +- 10 % of 2 f_m1 = 2871 Hz, modes 7 and 11 outside that band, every
    fitted value inside the script's physical ranges and none at a bound."""
    import importlib.util

    root = Path(__file__).resolve().parent.parent / "calibration"
    spec = importlib.util.spec_from_file_location("thesis_modes", root / "thesis_modes.py")
    tm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tm)
    gb, op = gj.load_gearbox()
    f = np.asarray(gj.natural_frequencies(gb, op))[1:]  # thesis numbering: the controller's pole not counted
    assert f[0] == pytest.approx(84.6, rel=0.02)
    for m in (8, 9, 10):
        assert f[m - 1] == pytest.approx(2871.0, rel=0.10), m
    for m in (7, 11):
        assert abs(f[m - 1] / 2871.0 - 1) > 0.10, m
    x = tm.present(gb)
    for (name, (lo, hi)), v in zip(tm.PARAMS, x):
        assert lo * 1.01 < v < hi / 1.01, name
    # the fit's first guesses are far from the result: the first mode moved from 15.4 Hz
    f0 = np.asarray(gj.natural_frequencies(tm.with_values(gb, jnp.asarray(tm.ASSUMED)), op))[1:]
    assert 10 < f0[0] < 20
    # the couplings' damping follows their fitted stiffness through zeta = 0.1 (c = 2 zeta sqrt(k I))
    inertias = (float(gb.motor.inertia), float(gb.load_inertia))
    for shaft, inertia in zip((gb.shafts[0], gb.shafts[2]), inertias):
        assert float(shaft.damping) == pytest.approx(0.2 * np.sqrt(float(shaft.stiffness) * inertia), rel=0.01)


def test_frf_static_limit_and_errors(linear):
    lm, _ = linear
    f0 = 1e-3  # Hz: quasi-static
    h = frf(lm, [f0], stage=0)[0]
    w = 2 * np.pi * f0
    static = lm.sensor @ np.linalg.solve(lm.K, -lm.mesh_vectors[0])
    assert h / (-(w**2)) == pytest.approx(static, rel=1e-6)
    with pytest.raises(ValueError, match="output = 'q7' is not allowed"):
        frf(lm, [100.0], output="q7")
    with pytest.raises(ValueError, match="stage = 2 is not allowed"):
        frf(lm, [100.0], stage=2)


@pytest.mark.slow
def test_lightly_damped_mode_matches_impulse_response_peak(thesis, linear):
    """Kick the linear time simulation along a mode shape; the spectrum of the modal
    coordinate peaks at that mode's damped frequency."""
    gb, op = thesis
    lm, md = linear
    lin = eqx.tree_at(lambda g: (g.mesh_stiffness, g.friction), gb, (gj.MeanStiffness(), gj.NoFriction()))
    # the least damped mode that the mesh drives (coupled to the line of action of stage 1)
    coupled = np.abs(md.shapes.T @ lm.mesh_vectors[0]) > 1e-3 * np.abs(md.shapes.T @ lm.mesh_vectors[0]).max()
    cand = [k for k in range(18) if coupled[k] and 200 < md.frequency_hz[k] < 5000]
    k = min(cand, key=lambda k: md.damping_ratio[k])
    poles = md.poles[md.poles.imag > 0]
    p = poles[np.argmin(np.abs(np.abs(poles) - 2 * np.pi * md.frequency_hz[k]))]
    f_damped = p.imag / (2 * np.pi)
    phi = md.shapes[:, k]
    kick = np.zeros(37)
    kick[18:36] = 1e-3 * phi / np.abs(phi[6:]).max()  # ~1 mm/s peak translational velocity
    r = gj.simulate(lin, op, duration=0.1, settle=0.0, dt=2e-6, y0_offset=jnp.asarray(kick))
    eta = np.asarray(r.q) @ (lm.M @ phi)
    eta = eta - eta.mean()
    fgrid = np.linspace(0.8 * f_damped, 1.2 * f_damped, 801)
    amp = np.asarray(gj.line_amplitude(eta, r.fs, jnp.asarray(fgrid)))
    f_peak = fgrid[np.argmax(amp)]
    assert f_peak == pytest.approx(f_damped, rel=0.01), (k, md.frequency_hz[k], md.damping_ratio[k])


def test_cli_modes_json(capsys):
    main(["modes", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert len(rep["modes"]) == 18
    f = [m["frequency_hz"] for m in rep["modes"]]
    assert f == sorted(f) and all(m["dominant_dofs"] for m in rep["modes"])


# ------------------------------------------------------------------ thesis trends



def _sweep_lines(gb, op, name, values):
    """Harmonics (n, stage, harmonic) and sidebands (n, stage, harmonic, order, side) of a
    one-parameter sweep, 0.3 s + 1 s per point."""
    ds = gj.sweep(gb, op, grid={name: values}, settings=gj.Settings(duration=1.0, settle=0.3), progress=False)
    assert np.all(ds.status.values == 0)
    return ds.harmonic_amplitude.values, ds.sideband_amplitude.values


@pytest.fixture(scope="module")
def wear_lines(thesis):
    gb, op = thesis
    ratios = [0.0, 0.02, 0.04, 0.06, 0.08, 0.10]
    # 1 s analysed: with 0.5 s the small stage-2 3x line (1191 Hz, at the stage-1 sensor) reads
    # a few per cent apart depending on the window, which would hide the comparison below
    return ratios, _sweep_lines(gb, op, "wear_ratio_1", ratios)


@pytest.mark.slow
def test_wear_trends(thesis, wear_lines):
    """The thesis (6.8-6.9) expects the 2nd and 3rd stage-1 harmonics and the
    stage-1 sidebands to rise with wear. The corrected model gives (README, model notes):
    the stiffness excitation at harmonic h scales with |sinc(h (1 - r) eps_a)|, so with
    eps_a = 1.669 the 3rd harmonic rises from its zero near r = 0 and the 2nd falls toward
    its zero at r = 10 %; and uniform wear, the same on every tooth, adds no shaft-order
    modulation, so the sidebands stay at the window-leakage level."""
    gb, _ = thesis
    ratios, (h, s) = wear_lines
    s = s[..., 0, :]
    k = [np.asarray([float(stiffness_harmonic(gb.stages[0], i, r)) for r in ratios]) for i in (2, 3)]
    assert np.all(np.diff(k[0]) < 0) and np.all(np.diff(k[1]) > 0)  # the analytic excitation
    assert np.all(np.diff(h[:, 0, 2]) > 0), h[:, 0, 2]  # 3x f_m1 rises monotonically (0.17 -> 3.6 m/s^2)
    assert np.all(np.diff(h[:, 0, 1]) < 0), h[:, 0, 1]  # 2x f_m1 falls monotonically, as its excitation
    assert np.max(np.abs(h[:, 1] / h[0, 1] - 1)) < 0.01  # stage 2 (unworn) is unchanged: measured 0.30 %
    assert np.all(s[:, 0] < 1e-3 * h[:, 0, :1, None])  # no sidebands from uniform wear


@pytest.mark.slow
@pytest.mark.parametrize("mode", MODES)
def test_breakage_trends(thesis, mode):
    """Thesis 5.11.4-5.11.5: tooth breakage raises the sidebands strongly (reproduced) and
    changes the harmonics: the fault acts on one tooth in z = 58, so the harmonics change
    by a few per cent only (thesis: 1x slightly down, 2x and 3x up). 1 s records: with
    0.5 s the Hann leakage of the harmonics hides the healthy sidebands."""
    gb, op = thesis
    h, s = _sweep_lines(with_breakage(gb, ToothBreakage(0.0, mode), 1), op, "breakage_severity_1", [0.0, 0.2, 0.4])
    s = s[..., 0, :]
    # every stage-1 sideband, 1x-3x, lower and upper; measured 100x to 30 000x over all modes and friction models
    assert np.all(s[1:, 0] > 10 * s[0, 0]), s[:, 0] / s[0, 0]
    assert np.max(np.abs(h[1:, 0] / h[0, 0] - 1)) < 0.15  # measured at most 11.1 % (EHL, triangular, 3x)
    # stage 2 barely sees a stage-1 fault: measured <= 2.6 %, most of it the fault's shaft-order
    # comb line 16 f_r1 = 396.0 Hz, 1.05 Hz from f_m2 = 397.05 Hz, inside the 1 s window's main lobe
    assert np.max(np.abs(h[1:, 1] / h[0, 1] - 1)) < 0.05


@pytest.mark.slow
def test_cli_simulate_with_faults(capsys):
    main(["simulate", "--json", "--duration", "0.4", "--settle", "0.1", "--no-progress", "--set", "wear_ratio_gear_1=0.04",
          "--set", "breakage_severity_1=0.4", "--set", "breakage_gear_1=gear", "--friction", "constant"])
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert "constant friction mu = 0.05" in cap.err
    assert rep["sideband_shaft_hz"][0] == pytest.approx(rep["shaft_frequency_hz"][1])  # gear 1's shaft
    sb = rep["sidebands"]["stage1"]["1"]
    assert sb["lower"] > 10 * rep["noise_floor"]["sidebands"]["stage1"]["1"]["lower"]


def test_gearbox_file_fault_keys(tmp_path):
    from gearjax.files.gearbox_file import GearboxFileError, default_gearbox_path

    text = default_gearbox_path().read_text()
    i = text.index("[[stage]]")
    j = text.index("\n", i)
    faulty = text[:j] + ('\nbreakage_severity = 0.4\nbreakage_mode = "slice"\nbreakage_gear = "gear"\nbreakage_tooth = 3'
                         '\nwear_ratio_gear = 0.06\nroughness_wear_gain = 4.0') + text[j:]
    p = tmp_path / "faulty.toml"
    p.write_text(faulty)
    gb, _ = gj.load_gearbox(p)
    st = gb.stages[0]
    assert (st.breakage.mode, float(st.breakage.severity), st.breakage.gear, st.breakage.tooth) == ("slice", 0.4, "gear", 3)
    assert float(st.wear_depth_gear) == pytest.approx(0.06 * float(st.geometry().L_CD)) and float(st.roughness_wear_gain) == 4.0
    assert gb.stages[1].breakage is None
    p.write_text(faulty.replace('breakage_gear = "gear"', 'breakage_gear = "g1"'))
    with pytest.raises(GearboxFileError, match="breakage gear = 'g1' is not allowed"):
        gj.load_gearbox(p)
    p.write_text(faulty.replace('"slice"', '"chip"'))
    with pytest.raises(GearboxFileError, match="breakage mode = 'chip' is not known"):
        gj.load_gearbox(p)
