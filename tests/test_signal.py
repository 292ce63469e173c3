"""Signal chain on synthetic signals with known content: spectra, lines, noise floor,
features, time synchronous averaging, bispectra; and gradients through the chain."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax.signal import synchronous as sync

FS = 10_000.0


def tones(t, amps, freqs, phases=None):
    phases = np.zeros(len(amps)) if phases is None else phases
    return sum(a * np.cos(2 * np.pi * f * t + p) for a, f, p in zip(amps, freqs, phases))


def test_sum_of_sinusoids_between_bins_reads_back_within_1_percent():
    t = np.arange(20_000) / FS  # 2 s: 0.5 Hz bins; the tones fall between bins
    amps, freqs = [1.0, 0.5, 0.2, 0.05], [123.37, 777.71, 2001.13, 3333.3]
    x = tones(t, amps, freqs, [0.3, 1.1, -2.0, 0.7])
    got = np.asarray(gj.line_amplitude(x, FS, jnp.array(freqs)))
    np.testing.assert_allclose(got, amps, rtol=0.01)
    # also segment-averaged, with 50 % overlap
    got = np.asarray(gj.line_amplitude(x, FS, jnp.array(freqs), nperseg=4096))
    np.testing.assert_allclose(got, amps, rtol=0.01)


def test_welch_spectrum_is_amplitude_correct_on_a_bin():
    t = np.arange(40_960) / FS
    x = 0.7 * np.sin(2 * np.pi * (FS / 4096 * 300) * t)  # exactly on bin 300 of 4096
    f, a = gj.welch_spectrum(x, FS, nperseg=4096)
    k = int(np.argmax(np.asarray(a)))
    assert float(f[k]) == pytest.approx(FS / 4096 * 300)
    assert float(a[k]) == pytest.approx(0.7, rel=1e-9)
    assert np.asarray(f)[1] == pytest.approx(FS / 4096)


def test_amplitude_modulated_carrier_gives_sidebands_of_the_right_amplitude():
    t = np.arange(30_000) / FS
    A, m, fm, fr = 2.0, 0.3, 1234.5, 27.3
    x = A * (1 + m * np.cos(2 * np.pi * fr * t + 0.4)) * np.cos(2 * np.pi * fm * t)
    ml = gj.mesh_line_amplitudes(x, FS, [fm], [fr], harmonics=(1, 2), sidebands=(1, 2))
    assert float(ml.harmonics[0, 0]) == pytest.approx(A, rel=0.01)
    np.testing.assert_allclose(np.asarray(ml.sidebands[0, 0, 0]), [A * m / 2] * 2, rtol=0.01)
    # no second harmonic and no second-order sidebands: they sit at the floor (leakage only)
    assert float(ml.harmonics[0, 1]) < 1e-3 * A
    assert float(jnp.max(ml.sidebands[0, 0, 1])) < 1e-3 * A
    np.testing.assert_allclose(np.asarray(ml.harmonic_frequency[0]), [fm, 2 * fm])
    np.testing.assert_allclose(np.asarray(ml.sideband_frequency[0, 0, 0]), [fm - fr, fm + fr])


def test_harmonics_in_white_noise_at_0_db_snr_after_averaging():
    rng = np.random.default_rng(0)
    t = np.arange(200_000) / FS
    amps = [1.0, 0.5, 0.3]
    x = tones(t, amps, [500.3, 1000.6, 1500.9], [0.1, 2.0, -1.0])
    power = np.mean(x**2)
    noise = rng.normal(0.0, np.sqrt(power), t.size)  # SNR 0 dB
    ml = gj.mesh_line_amplitudes(x + noise, FS, [500.3], [40.0], nperseg=4096)
    np.testing.assert_allclose(np.asarray(ml.harmonics[0]), amps, rtol=0.04)
    # the floor is the averaged noise amplitude sqrt(6 s^2 / nperseg) (Hann: 1.5 bins noise bandwidth)
    expected = np.sqrt(6 * power / 4096)
    np.testing.assert_allclose(np.asarray(ml.harmonic_floor[0]), expected, rtol=0.1)
    np.testing.assert_allclose(np.asarray(ml.sideband_floor[0]), expected, rtol=0.1)
    # no sidebands in this signal: they read the noise, harmonics stand far above it
    assert float(jnp.max(ml.sidebands / ml.sideband_floor)) < 2.0
    np.testing.assert_allclose(np.asarray(ml.harmonics / ml.harmonic_floor)[0], np.array(amps) / expected, rtol=0.1)
    # one segment: the floor is the median of a Rayleigh amplitude, 0.83 of its RMS
    fl = gj.noise_floor(noise, FS, 2500.0, band=200.0)
    assert float(fl) == pytest.approx(np.sqrt(np.log(2)) * np.sqrt(6 * power / t.size), rel=0.05)


def test_line_amplitude_errors():
    x = np.zeros(1000)
    with pytest.raises(ValueError, match="fs = 1000 Hz cannot resolve the requested lines"):
        gj.mesh_line_amplitudes(x, 1000.0, [200.0], [10.0], harmonics=(1, 2, 3))
    with pytest.raises(ValueError, match="nperseg = 5000 is not allowed"):
        gj.line_amplitude(x, 1000.0, 10.0, nperseg=5000)
    with pytest.raises(ValueError, match="overlap = 1.0 is not allowed"):
        gj.line_amplitude(x, 1000.0, 10.0, nperseg=100, overlap=1.0)
    with pytest.raises(ValueError, match="band = 1 Hz holds fewer than 2 spectral bins"):
        gj.noise_floor(x, 1000.0, 100.0, band=1.0)
    with pytest.raises(ValueError, match="lower sideband falls below 0 Hz"):
        gj.mesh_line_amplitudes(x, 1000.0, [20.0], [30.0])


def test_line_frequency_check_under_jit():
    x = jnp.zeros(1000)

    @jax.jit
    def f(fm):
        return gj.mesh_line_amplitudes(x, 1000.0, fm[None], jnp.array([10.0]), floor=False).harmonics

    assert np.all(np.isfinite(np.asarray(f(jnp.array(100.0)))))
    with pytest.raises(Exception, match="outside \\[0, fs/2"):
        jax.block_until_ready(f(jnp.array(200.0)))


def test_noise_floor_check_under_jit():
    """Too coarse a resolution for the floor's band under `jit`: the check fails when the
    program runs, whether the shaft frequency is traced or only the signal (whose
    spectrum's bins the count reads)."""
    x = jnp.asarray(np.random.default_rng(0).normal(size=4000))

    @jax.jit
    def f(fr):
        return gj.mesh_line_amplitudes(x, FS, jnp.array([731.0]), fr[None]).harmonic_floor

    assert np.all(np.isfinite(np.asarray(f(jnp.array(60.0)))))
    with pytest.raises(Exception, match="fewer than 2 spectral bins beside a line"):
        jax.block_until_ready(f(jnp.array(12.5)))
    g = jax.jit(lambda v, fr: gj.mesh_line_amplitudes(v, FS, [731.0], [fr]).sideband_floor, static_argnums=1)
    assert np.all(np.isfinite(np.asarray(g(x, 60.0))))
    with pytest.raises(Exception, match="fewer than 2 spectral bins beside a line"):
        jax.block_until_ready(g(x, 12.5))


def test_mesh_lines_of_a_concrete_signal_match_the_traced_path():
    """A concrete signal runs `mesh_line_amplitudes` as one compiled program and checks its
    results afterwards; under `jit` (here with the signal traced) the same function runs
    inside the caller's program with traced checks: the same lines, floors and frequencies, and the concrete
    path raises the noise floor's error by name."""
    rng = np.random.default_rng(3)
    t = np.arange(20_000) / FS
    x = tones(t, [1.0, 0.4, 0.2], [731.0, 1462.0, 2193.0], [0.3, 1.0, -0.7]) + 0.05 * rng.normal(size=t.size)
    args = (FS, [731.0, 210.0], [24.0, 12.5])
    eager = gj.mesh_line_amplitudes(x, *args, harmonics=(1, 2, 3), sidebands=(1, 2), nperseg=8192)
    traced = jax.jit(lambda v: gj.mesh_line_amplitudes(v, *args, harmonics=(1, 2, 3), sidebands=(1, 2),
                                                       nperseg=8192))(jnp.asarray(x))
    for a, b in zip(eager, traced):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="band = 6.25 Hz holds fewer than 2 spectral bins"):
        gj.mesh_line_amplitudes(x[:4000], *args)


def test_time_domain_features():
    t = np.arange(100_000) / FS
    s = 3.0 * np.sin(2 * np.pi * 50 * t) + 1.0  # the mean is removed (Eq 3.1)
    assert float(gj.rms(s)) == pytest.approx(3 / np.sqrt(2), rel=1e-6)
    assert float(gj.peak(s)) == pytest.approx(4.0, rel=1e-6)
    assert float(gj.kurtosis(s)) == pytest.approx(1.5, rel=1e-4)
    assert float(gj.crest_factor(s - 1.0)) == pytest.approx(np.sqrt(2), rel=1e-4)
    # peak and RMS about the same reference (the mean): the offset of 1 changes nothing
    assert float(gj.crest_factor(s)) == pytest.approx(np.sqrt(2), rel=1e-4)
    g = np.random.default_rng(1).normal(size=400_000)
    assert float(gj.kurtosis(g)) == pytest.approx(3.0, abs=0.05)
    # an impulse train is impulsive: high crest factor and kurtosis
    imp = np.zeros(10_000)
    imp[::1000] = 1.0
    assert float(gj.kurtosis(imp)) > 50 and float(gj.crest_factor(imp)) > 9


# ------------------------------------------------------------------ synchronous averaging

def periodic(theta):
    """A waveform periodic in the shaft angle: shaft orders 1 and 3, and a 'mesh' at order 20."""
    return np.cos(theta) + 0.5 * np.cos(3 * theta + 1.0) + 0.3 * np.cos(20 * theta + 0.5)


def drifting_record(ppr, drift=0.02, f0=20.0, duration=6.0, sigma=1.0, seed=2):
    t = np.arange(int(duration * FS)) / FS
    theta = 2 * np.pi * f0 * (t + 0.5 * drift * t**2 / duration)  # speed rises by `drift` over the record
    tach = (np.mod(theta * ppr / (2 * np.pi), 1.0) < 0.5).astype(float)
    noise = np.random.default_rng(seed).normal(0.0, sigma, t.size)
    return t, theta, tach, noise


@pytest.mark.parametrize("ppr", [1, 10])
def test_tsa_recovers_waveform_under_2_percent_drift_and_improves_snr_by_sqrt_n(ppr):
    t, theta, tach, noise = drifting_record(ppr)
    t_p = gj.tach_pulses(tach, FS, ppr)
    # the mean speed is what the pulses say
    f_mean = (len(t_p) - 1) / ppr / (t_p[-1] - t_p[0])
    f_true = (theta[-1] - theta[0]) / (2 * np.pi) / (t[-1] - t[0])
    assert f_mean == pytest.approx(f_true, rel=2e-3)
    angle, a, b = sync.angle_from_pulses(t_p, ppr, FS, t.size)
    x = periodic(theta) + noise
    s = gj.tsa(x[a:b], angle)
    n = s.n_rev
    assert n >= 100
    # the angle of the first pulse is the TSA's zero
    theta0 = np.round(np.interp(t_p[0], t, theta) / (2 * np.pi / ppr)) * 2 * np.pi / ppr
    truth = periodic(theta0 + np.asarray(s.angle))
    err = np.asarray(s.average) - truth
    # averaging is linear: the TSA of the noise alone is the error's noise part
    s_noise = gj.tsa(noise[a:b], angle, s.samples_per_rev)
    one_rev = float(np.std(np.asarray(s_noise.resampled), axis=1).mean())
    averaged = float(np.std(np.asarray(s_noise.average)))
    assert one_rev / averaged == pytest.approx(np.sqrt(n), rel=0.15)
    # and the error beyond noise (tach quantisation, interpolation) stays well below it
    assert np.sqrt(np.mean(err**2)) < 1.5 * averaged
    # the periodic part of the average reads the right orders (order spectrum of the average)
    amp = np.abs(np.fft.rfft(np.asarray(s.average))) * 2 / s.samples_per_rev
    np.testing.assert_allclose(amp[[1, 3, 20]], [1.0, 0.5, 0.3], atol=0.02)


def test_tsa_of_simulation_uses_its_shaft_angle():
    """A 'simulation' whose input shaft angle drifts: TSA over the angle, any shaft."""
    t, theta, _, noise = drifting_record(1, drift=0.02, sigma=0.2)

    class Fake:  # the two fields of Response that TSA needs
        shaft_angle = np.stack([theta * 0, theta, theta * 16 / 48, theta * 0, theta * 16 / 48 * 24 / 40, theta * 0], 1)

    ang = sync.response_angle(Fake, "intermediate")
    x = np.cos(3 * ang) + noise  # order 3 of the intermediate shaft
    s = gj.tsa(x, ang)
    amp = np.abs(np.fft.rfft(np.asarray(s.average))) * 2 / s.samples_per_rev
    assert amp[3] == pytest.approx(1.0, abs=0.02)
    assert amp[1] < 0.05
    with pytest.raises(ValueError, match="shaft = 'idler' is not allowed"):
        sync.response_angle(Fake, "idler")


def test_order_spectrum_and_order_lines_are_sharp_under_drift():
    t, theta, _, noise = drifting_record(1, drift=0.05, sigma=0.1)
    x = 0.8 * (1 + 0.25 * np.cos(theta)) * np.cos(20 * theta)  # order 20 modulated at order 1
    # in the time domain the 5 % drift smears the line over ~20 bins ...
    ml_t = gj.mesh_line_amplitudes(x, FS, [20 * 20.5], [20.5])
    assert float(ml_t.harmonics[0, 0]) < 0.5
    # ... resampled to the angle it reads the amplitudes
    ml = gj.order_lines(x + noise, theta, [20.0], [1.0], harmonics=(1,))
    assert float(ml.harmonics[0, 0]) == pytest.approx(0.8, rel=0.01)
    np.testing.assert_allclose(np.asarray(ml.sidebands[0, 0, 0]), [0.1, 0.1], rtol=0.05)
    o, a = gj.order_spectrum(x, theta, revs_per_segment=16)
    assert float(o[int(np.argmax(np.asarray(a)))]) == pytest.approx(20.0)
    assert float(o[1]) == pytest.approx(1 / 16)


def test_tach_errors():
    with pytest.raises(ValueError, match="found 3 pulses .* at least 21"):
        gj.tach_pulses(np.tile([0.0] * 5 + [5.0] * 5, 3), FS, 10)
    tach = np.tile([0.0] * 5 + [5.0] * 5, 40)
    tach[200:215] = 0.0  # a missed pulse
    with pytest.raises(ValueError, match="a pulse was missed"):
        gj.tach_pulses(tach, FS, 1)
    with pytest.raises(ValueError, match="ppr = 0"):
        gj.tach_pulses(tach, FS, 0)
    with pytest.raises(ValueError, match="angle must increase"):
        gj.tsa(np.zeros(100), np.r_[np.arange(50), np.arange(50)[::-1]] * 1.0)


# ------------------------------------------------------------------ bispectra

L = 512


def framed(n_frames, make, seed=3):
    """Concatenated frames of L samples, each with its own random phases (so only
    phase relations that hold in every frame survive averaging)."""
    rng = np.random.default_rng(seed)
    n = np.arange(L) / FS
    return np.concatenate([make(n, rng) for _ in range(n_frames)])


F_C, F_M = 100 * FS / L, 6 * FS / L  # on bins 100 and 6


def test_msb_of_phase_coupled_modulation_peaks_with_coherence_one():
    def am(n, rng):
        pc, pm = rng.uniform(-np.pi, np.pi, 2)
        return (1 + 0.4 * np.cos(2 * np.pi * F_M * n + pm)) * np.cos(2 * np.pi * F_C * n + pc) + 0.01 * rng.normal(size=L)

    x = framed(90, am)
    msb = gj.modulation_bispectrum(x, FS, nperseg=L, overlap=0.0, n_mod=20, n_carrier=160)
    mag = np.abs(np.asarray(msb.B))
    # f1 = 0 is the power spectrum squared (Eq 3.36), and f1 of 1-2 bins couples the carrier's own
    # Hann main lobe (+-2 bins) with itself: look at modulation beyond the main lobe
    mag[:3] = 0
    i, j = np.unravel_index(np.argmax(mag), mag.shape)
    assert (float(msb.f_mod[i]), float(msb.f_carrier[j])) == pytest.approx((F_M, F_C))
    assert float(msb.b2[i, j]) > 0.99
    # magnitude: |X(fc+fm)| |X(fc-fm)| |X(fc)|^2 = 0.2 * 0.2 * 1 (Eq 3.32)
    assert mag[i, j] == pytest.approx(0.04, rel=0.02)
    # the slice at the carrier over modulating frequencies, at exact frequencies
    B, b2 = gj.msb_slice(x, FS, F_C, [F_M, 2 * F_M], nperseg=L, overlap=0.0)
    assert float(b2[0]) > 0.99 and float(b2[1]) < 0.1


def test_msb_of_independent_tones_has_coherence_near_zero():
    def independent(n, rng):
        p = rng.uniform(-np.pi, np.pi, 3)
        return sum(a * np.cos(2 * np.pi * f * n + q) for a, f, q in zip([1.0, 0.2, 0.2], [F_C, F_C - F_M, F_C + F_M], p))

    x = framed(90, independent)
    B, b2 = gj.msb_slice(x, FS, F_C, [F_M], nperseg=L, overlap=0.0)
    assert float(b2[0]) < 0.05  # ~1/90 expected from finite averaging
    msb = gj.modulation_bispectrum(x, FS, nperseg=L, overlap=0.0, n_mod=20, n_carrier=160)
    assert float(msb.b2[6, 100]) < 0.05


def test_conventional_bispectrum_quadratic_phase_coupling():
    f1, f2 = 40 * FS / L, 70 * FS / L

    def qpc(coupled):
        def make(n, rng):
            p1, p2, p3 = rng.uniform(-np.pi, np.pi, 3)
            p3 = p1 + p2 if coupled else p3
            return (np.cos(2 * np.pi * f1 * n + p1) + np.cos(2 * np.pi * f2 * n + p2)
                    + 0.5 * np.cos(2 * np.pi * (f1 + f2) * n + p3) + 0.1 * rng.normal(size=L))
        return make

    bc = gj.bispectrum(framed(90, qpc(True)), FS, nperseg=L, overlap=0.0)
    bi = gj.bispectrum(framed(90, qpc(False)), FS, nperseg=L, overlap=0.0)
    assert float(bc.f[40]) == pytest.approx(f1)
    assert float(bc.b2[40, 70]) > 0.95 and float(bc.b2[70, 40]) > 0.95  # symmetric (Eq 3.29)
    assert float(bi.b2[40, 70]) < 0.05
    assert abs(complex(bc.B[40, 70])) == pytest.approx(0.5, rel=0.05)  # |X(f1)||X(f2)||X(f1+f2)|


def test_bicoherences_stay_in_unit_interval():
    x = np.random.default_rng(4).normal(size=20_000)
    x = x + np.cos(2 * np.pi * 0.05 * np.arange(x.size)) * (1 + 0.5 * x)
    b = gj.bispectrum(x, FS, nperseg=256, overlap=0.7)
    m = gj.modulation_bispectrum(x, FS, nperseg=256, overlap=0.7)
    for b2 in (b.b2, m.b2):
        b2 = np.asarray(b2)
        assert np.all(np.isfinite(b2)) and b2.min() >= 0.0 and b2.max() <= 1.0 + 1e-12
    assert b.b2.shape == (65, 65) and m.b2.shape == (33, 129)


# ------------------------------------------------------------------ gradients

@pytest.fixture(scope="module")
def simulated(thesis):
    gb, op = thesis
    return gb.stages[0].z_p, gj.simulate(gb, op, duration=0.4, settle=0.3, dt=5e-6)


def test_grad_through_line_extraction_of_a_simulated_signal(simulated):
    _, r = simulated
    x0 = r.sensor
    fm, fr = r.mesh_frequency, r.shaft_frequency[:2]

    def loss(x):
        ml = gj.mesh_line_amplitudes(x, r.fs, fm, fr, harmonics=(1, 2), sidebands=(1,), floor=False)
        return jnp.sum(jnp.log(ml.harmonics)) + jnp.sum(ml.sidebands)

    g = jax.grad(loss)(x0)
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.max(jnp.abs(g))) > 0
    # small step: the healthy model's sidebands are ~1e-5 of the signal, and |.| is only smooth away from 0
    v = jax.random.normal(jax.random.PRNGKey(0), x0.shape) * 1e-7 * float(jnp.std(x0))
    fd = (loss(x0 + v) - loss(x0 - v)) / 2
    assert float(jnp.vdot(g, v)) == pytest.approx(float(fd), rel=1e-4)


def test_grad_through_tsa_and_order_lines(simulated):
    z, r = simulated  # stage-1 pinion teeth: the stage-1 mesh order of the input shaft
    ang = sync.response_angle(r, "input")

    def loss(x):
        return gj.order_lines(x, ang, [float(z)], [1.0], harmonics=(1,), floor=False).harmonics[0, 0]

    g = jax.grad(loss)(r.sensor)
    assert np.all(np.isfinite(np.asarray(g)))
    # the order-domain and time-domain readings of a steady simulation agree
    ml = gj.mesh_lines(r, harmonics=(1,))
    assert float(loss(r.sensor)) == pytest.approx(float(ml.harmonics[0, 0]), rel=0.05)


def test_simulation_report_has_a_floor_far_below_the_mesh_harmonics(simulated):
    from gearjax.workflows.reports import mesh_report

    _, r = simulated  # 0.4 s: 2.5 Hz bins, enough for a floor within f_r/2 of each line
    rep = mesh_report(r, {})
    for st in ("stage1", "stage2"):
        for i in ("1", "2"):
            assert rep["harmonics"][st][i] > 100 * rep["noise_floor"]["harmonics"][st][i]


def test_sidebands_the_window_cannot_resolve_are_not_values():
    """A sideband j f_r from its harmonic is resolved by the Hann window when it lies at
    least 2 frequency bins (fs/N) away. Two records of the same 1 kHz line with 10 %
    sidebands at +-25 Hz: 0.2 s (5 bins) reads 0.1; 0.05 s (1.25 bins) would read 0.26, most
    of it the harmonic's main lobe, and the report gives null with the reason."""
    from gearjax.workflows.reports import format_lines, lines_report

    fs = 20_000.0
    for seconds, resolved in ((0.2, True), (0.05, False)):
        t = np.arange(int(seconds * fs)) / fs
        x = (1 + 0.2 * np.cos(2 * np.pi * 25 * t)) * np.cos(2 * np.pi * 1000 * t)
        ml = gj.mesh_line_amplitudes(x, fs, [1000.0], [25.0], harmonics=(1,), sidebands=(1,), floor=False)
        assert float(ml.sideband_bins[0, 0]) == pytest.approx(25 * seconds)
        rep = lines_report(ml, [1000.0], [25.0], {}, "m/s^2", with_floor=False)
        sb = rep["sidebands"]["stage1"]["1"]
        if resolved:
            assert sb == {"lower": pytest.approx(0.1, rel=1e-3), "upper": pytest.approx(0.1, rel=1e-3)}
        else:
            assert float(ml.sidebands[0, 0, 0, 0]) > 0.2  # what a value would have claimed: over twice the truth
            assert sb["lower"] is None and sb["upper"] is None
            assert "1.25 frequency bins" in sb["unresolved"] and "1.6 times longer" in sb["unresolved"]
            assert "sidebands unresolved" in format_lines(rep, "x")


def test_sidebands_under_their_harmonics_leakage_are_not_values():
    """Resolved by the window but no stronger than the harmonic's Hann leakage there (the
    sidelobe envelope 1/(pi d (d^2 - 1)) = 2.65e-3 at d = 5 bins), a sideband cannot be
    told from that leakage: a record with none (reading 1e-17) and one with 0.1 % sidebands
    give null with the level; 1 % sidebands are values, within 0.1 %. No floor needed."""
    from gearjax.workflows.reports import lines_report

    fs, seconds = 20_000.0, 0.2
    t = np.arange(int(seconds * fs)) / fs
    env = 1 / (np.pi * 5 * 24)
    for m, value in ((0.0, False), (0.002, False), (0.02, True)):
        x = (1 + m * np.cos(2 * np.pi * 25 * t)) * np.cos(2 * np.pi * 1000 * t)
        ml = gj.mesh_line_amplitudes(x, fs, [1000.0], [25.0], harmonics=(1,), sidebands=(1,), floor=False)
        sb = lines_report(ml, [1000.0], [25.0], {}, "m/s^2", with_floor=False)["sidebands"]["stage1"]["1"]
        if value:
            assert sb == {"lower": pytest.approx(m / 2, rel=1e-3), "upper": pytest.approx(m / 2, rel=1e-3)}
        else:
            assert sb["lower"] is None and sb["upper"] is None
            assert sb["below"] == {"lower": pytest.approx(env, rel=1e-3), "upper": pytest.approx(env, rel=1e-3)}
            assert sb["unresolved"].startswith("lower: below the leakage of its harmonic (0.00265 m/s^2")


def test_decimate_filter_response():
    """The anti-alias filter's taps (factor 4, defaults): odd, unit gain at 0 Hz, flat in the
    pass band (to 0.8 of the new Nyquist frequency) and 100 dB down from the new Nyquist
    frequency on, its response evaluated on a fine grid (measured 1.13e-5 and 9.94e-6)."""
    from gearjax.signal.filters import lowpass_taps

    h = lowpass_taps(4)
    assert h.size % 2 == 1 and abs(h.sum() - 1) < 1e-14
    np.testing.assert_allclose(h, h[::-1], rtol=0, atol=1e-17)
    w = np.linspace(0.0, 0.5, 20001)  # cycles per input sample
    H = np.abs(np.exp(-2j * np.pi * np.outer(w, np.arange(h.size) - (h.size - 1) / 2)) @ h)
    assert np.max(np.abs(H[w <= 0.8 * 0.125] - 1)) < 2e-5
    assert np.max(H[w >= 0.125]) < 1.1e-5
    assert np.max(np.abs(H[w <= 0.8 * 0.125] - 1)) > 1e-7  # a real window design, not an ideal response


def test_decimate_removes_what_point_sampling_folds():
    """A 48.8 kHz tone sampled at 200 kHz: kept every 4th sample it folds onto 1200 Hz at
    full amplitude; `decimate` leaves less than 1e-4 of it there, keeps the 1 kHz and 20 kHz
    tones (the pass band's edge) to 3e-5, and its samples lie at the input's times."""
    fs = 2e5
    t = np.arange(40_000) / fs
    inband = np.cos(2 * np.pi * 1000.3 * t + 0.3) + 0.5 * np.cos(2 * np.pi * 20_000.0 * t)
    x = inband + np.cos(2 * np.pi * 48_800.0 * t)
    y, fs2 = gj.decimate(x, fs, 4)
    assert fs2 == 5e4 and y.shape == (10_000,)
    inner = slice(200, -200)  # away from the filter's edge transients
    f = jnp.array([1000.3, 1200.0, 20_000.0])
    point = np.asarray(gj.line_amplitude(x[::4][inner], fs2, f))
    dec = np.asarray(gj.line_amplitude(np.asarray(y)[inner], fs2, f))
    assert point[1] > 0.99  # the fold the filter is for
    assert dec[1] < 1e-4
    np.testing.assert_allclose(dec[[0, 2]], [1.0, 0.5], rtol=3e-5)
    np.testing.assert_allclose(np.asarray(y)[inner], inband[::4][inner], rtol=0, atol=5e-5)


def test_decimate_under_jax_transformations():
    """`jit` equals eager; `vmap` over a batch, and a batch axis in `x`, equal a loop; the
    derivative of a decimated line's amplitude in the tone's amplitude equals central
    differences."""
    fs = 1e4
    t = np.arange(3000) / fs
    rng = np.random.default_rng(1)
    X = rng.normal(size=(3, t.size)) + np.cos(2 * np.pi * 400.0 * t)
    eager = np.asarray(gj.decimate(X[0], fs, 3)[0])
    np.testing.assert_allclose(np.asarray(jax.jit(lambda v: gj.decimate(v, fs, 3)[0])(X[0])), eager, rtol=1e-13,
                               atol=1e-15)
    loop = np.stack([np.asarray(gj.decimate(v, fs, 3)[0]) for v in X])
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda v: gj.decimate(v, fs, 3)[0])(jnp.asarray(X))), loop,
                               rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.asarray(gj.decimate(X, fs, 3)[0]), loop, rtol=1e-13, atol=1e-15)

    def amp(a):
        y, f2 = gj.decimate(a * jnp.cos(2 * jnp.pi * 400.0 * jnp.asarray(t)) + jnp.asarray(X[1]), fs, 3)
        return gj.line_amplitude(y[100:-100], f2, 400.0)

    g = float(jax.grad(amp)(0.7))
    h = 1e-6
    fd = (float(amp(0.7 + h)) - float(amp(0.7 - h))) / (2 * h)
    assert abs(g) > 0.1 and g == pytest.approx(fd, rel=1e-6)


def test_decimate_errors():
    x = np.zeros(1000)
    with pytest.raises(ValueError, match="factor = 0 is not allowed: it must be an integer >= 1"):
        gj.decimate(x, 1e4, 0)
    with pytest.raises(ValueError, match="factor = 2.5 is not allowed"):
        gj.decimate(x, 1e4, 2.5)
    with pytest.raises(ValueError, match="passband = 1.0 is not allowed: it must lie in \\(0, 1\\)"):
        gj.decimate(x, 1e4, 2, passband=1.0)
    with pytest.raises(ValueError, match="attenuation_db = 10 dB is not allowed"):
        gj.decimate(x, 1e4, 2, attenuation_db=10)
    with pytest.raises(ValueError, match="x has 100 samples, fewer than the 259 taps"):
        gj.decimate(x[:100], 1e4, 4)
    assert gj.decimate(x, 1e4, 1)[1] == 1e4


@pytest.fixture(scope="module")
def fast_sampled(thesis):
    """The thesis gearbox, 0.05 s + 0.1 s point-sampled at 200 kHz (the 5 us step's rate)."""
    gb, op = thesis
    return gj.simulate(gb, op, duration=0.1, settle=0.05, fs=2e5, sensor_filter="none")


def _harmonics(r, x, fs):
    fm, fr = np.asarray(r.mesh_frequency), np.asarray(r.shaft_frequency)[:2]
    return np.asarray(gj.mesh_line_amplitudes(x, fs, fm, fr, floor=False).harmonics)


def test_decimated_model_lines_equal_the_fast_sampled_ones(fast_sampled):
    """The thesis gearbox sampled at 200 kHz: decimated to 50 kHz its 1x-3x mesh lines
    equal the 200 kHz ones to 1e-5 (measured 3.8e-6); point-sampled at 50 kHz the 3x f_m2
    line reads more than 5 % off (measured 13.7 %: the 34th f_m1 harmonic folds 1.8 Hz
    from it, docs/model/numerics.md)."""
    r = fast_sampled
    ref = _harmonics(r, r.sensor, 2e5)
    y, fs = gj.decimate(r.sensor, 2e5, 4)
    assert np.max(np.abs(_harmonics(r, y, fs) / ref - 1)) < 1e-5
    assert abs(_harmonics(r, np.asarray(r.sensor)[::4], 5e4)[1, 2] / ref[1, 2] - 1) > 0.05


def test_sinc2_compensation_response():
    """`sensor_filter="sinc2"`'s response, as its docstrings state it: the triangular mean
    times the 9-tap compensation is flat to 5e-6 up to fs/5 (measured 4.0e-6), and what
    folds below fs/10 from about a multiple of fs is 38 dB down or more, below fs/40 63 dB."""
    from gearjax.model.simulate import SINC2_BAND, sinc2_compensation

    c = sinc2_compensation()
    assert c.shape == (9,) and np.allclose(c, c[::-1], rtol=0, atol=0)
    x = np.linspace(0.0, 0.5, 20001)
    H = np.real(np.exp(-2j * np.pi * np.outer(x, np.arange(-4, 5))) @ c)
    band = x <= SINC2_BAND
    assert np.max(np.abs(H[band] * np.sinc(x[band]) ** 2 - 1)) < 5e-6
    # content at k fs +- x fs (k >= 1) lands at x fs with gain H(x) sinc^2(k -+ x); k = 1, minus, is the largest
    fold = np.abs(H * np.sinc(1.0 - x) ** 2)
    assert np.max(fold[x <= 0.1]) < 10 ** (-38 / 20) and np.max(fold[x <= 0.025]) < 10 ** (-63 / 20)
    assert np.max(fold[x <= 0.1]) > 10 ** (-39 / 20)  # and the stated figure is the bound, not a loose one


def test_sinc2_sensor_reads_the_fast_sampled_lines(thesis, fast_sampled):
    """At the default 50 kHz, `simulate(sensor_filter="sinc2")` reads the six 1x-3x lines
    of the thesis gearbox within 2e-4 of their 200 kHz values (measured 8.7e-5, which is
    the size of the RK4 step's own error on these lines, benchmarks/README.md), the 3x
    f_m2 line among them that point sampling reads 13.7 % off; its states are those of the
    unfiltered run; a settling time shorter than the filter's 5 samples is named."""
    gb, op = thesis
    r = fast_sampled
    ref = _harmonics(r, r.sensor, 2e5)
    f = gj.simulate(gb, op, duration=0.1, settle=0.05, sensor_filter="sinc2")
    assert f.fs == pytest.approx(5e4) and f.sensor.shape == (5000,) and f.sensor_filter == "sinc2"
    np.testing.assert_allclose(np.asarray(f.t), np.asarray(r.t)[::4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(f.q), np.asarray(r.q)[::4], rtol=0, atol=1e-15)
    got = np.asarray(gj.mesh_lines(f).harmonics)
    assert np.max(np.abs(got / ref - 1)) < 2e-4
    with pytest.raises(ValueError, match=r"settle = 5e-05 s is too short for sensor_filter = 'sinc2'.*settle >= 0.0001 s"
                       r".*or sensor_filter = 'none'"):
        gj.simulate(gb, op, duration=0.01, settle=5e-5, sensor_filter="sinc2")
    with pytest.raises(ValueError, match="sensor_filter = 'kaiser' is not known: 'auto' .*, 'none' .* or 'sinc2'"):
        gj.simulate(gb, op, duration=0.01, sensor_filter="kaiser")
    with pytest.raises(ValueError, match="Settings.sensor_filter = 'x' is not known"):
        gj.Settings(sensor_filter="x")


def test_default_sensor_filter_is_sinc2_where_the_settling_time_allows(thesis):
    """`sensor_filter="auto"`, the default of `simulate` and `Settings`: the sinc2 sensor
    where `settle` >= 5/fs (the same arrays as asking for it), point samples where the
    settling time is shorter (the same arrays as `sensor_filter="none"`), and
    `Response.sensor_filter` says which was used."""
    gb, op = thesis
    kw = dict(duration=0.004, dt=5e-6)
    auto = gj.simulate(gb, op, settle=0.002, **kw)
    sinc2 = gj.simulate(gb, op, settle=0.002, sensor_filter="sinc2", **kw)
    point = gj.simulate(gb, op, settle=0.002, sensor_filter="none", **kw)
    assert auto.sensor_filter == "sinc2" and point.sensor_filter == "none"
    np.testing.assert_array_equal(np.asarray(auto.sensor), np.asarray(sinc2.sensor))
    assert np.max(np.abs(np.asarray(auto.sensor) - np.asarray(point.sensor))) > 0  # a different sampling
    for settle in (0.0, 9.9e-5):  # under 5 samples at 50 kHz
        a = gj.simulate(gb, op, settle=settle, **kw)
        p = gj.simulate(gb, op, settle=settle, sensor_filter="none", **kw)
        assert a.sensor_filter == "none"
        np.testing.assert_array_equal(np.asarray(a.sensor), np.asarray(p.sensor))
    assert gj.Settings().resolved_sensor_filter == "sinc2"
    assert gj.Settings(settle=0.0).resolved_sensor_filter == "none"
    assert gj.Settings(settle=0.0, sensor_filter="none").resolved_sensor_filter == "none"
