"""JAX transformations of the simulator: grad vs finite differences, jit vs eager, vmap vs loop."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax.model.dynamics import build_model, static_equilibrium, vector_field

SHORT = dict(duration=0.01, settle=0.002, dt=5e-6)


def with_params(gb, theta):
    """theta = [mesh damping ratio of stage 1, k_l of stage 1 / 1e10 N/m^2, wear depth of stage 1 / 1e-4 m]."""
    return eqx.tree_at(
        lambda g: (g.stages[0].damping_ratio, g.stages[0].stiffness_density, g.stages[0].wear_depth),
        gb, (theta[0], theta[1] * 1e10, theta[2] * 1e-4))


@pytest.fixture(scope="module")
def harmonic_loss(thesis):
    gb, op = thesis

    @jax.jit
    def loss(theta):
        r = gj.simulate(with_params(gb, theta), op, **SHORT)
        return gj.mesh_lines(r).harmonics[0, 1]  # 2nd stage-1 mesh harmonic (m/s^2)

    return loss


@pytest.mark.slow
def test_grad_matches_central_differences(harmonic_loss, thesis):
    theta = jnp.array([0.05, 1.09, 1.36])  # xi, k_l (1e10 N/m^2), wear 136 um = 2 % of L_CD
    g = jax.grad(harmonic_loss)(theta)
    assert np.all(np.isfinite(np.asarray(g)))
    for i, h in enumerate([1e-4, 1e-4, 1e-3]):
        e = jnp.zeros(3).at[i].set(h)
        fd = (harmonic_loss(theta + e) - harmonic_loss(theta - e)) / (2 * h)
        assert float(g[i]) == pytest.approx(float(fd), rel=2e-3, abs=1e-6 * abs(float(harmonic_loss(theta)))), i
    # adjoint="reverse" (tableau RK4, the cheaper reverse pass) gives the same gradient as the
    # default "auto" (RK4Unrolled)
    gb, op = thesis
    g_rev = jax.grad(lambda th: gj.mesh_lines(gj.simulate(with_params(gb, th), op, adjoint="reverse",
                                                          **SHORT)).harmonics[0, 1])(theta)
    np.testing.assert_allclose(g_rev, g, rtol=1e-9, atol=0)


def test_vector_field_jit_equals_eager(thesis):
    gb, op = thesis
    m = build_model(gb, op)
    y = jnp.concatenate([static_equilibrium(m), jnp.zeros(19)]).at[20].set(0.3)
    f_jit = jax.jit(vector_field)(1.234e-3, y, m)
    with jax.disable_jit():
        m_e = build_model(gb, op)
        f_eager = vector_field(1.234e-3, y, m_e)
    np.testing.assert_allclose(np.asarray(f_jit), np.asarray(f_eager), rtol=1e-12, atol=1e-9)


def test_simulate_jit_equals_eager(thesis):
    gb, op = thesis
    kw = dict(duration=2e-4, settle=0.0, dt=5e-6)
    r_jit = gj.simulate(gb, op, **kw)
    with jax.disable_jit():
        r_eager = gj.simulate(gb, op, **kw)
    np.testing.assert_allclose(np.asarray(r_jit.q), np.asarray(r_eager.q), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(np.asarray(r_jit.sensor), np.asarray(r_eager.sensor), rtol=1e-8, atol=1e-9)


@pytest.mark.slow
def test_vmap_over_wear_equals_loop(thesis):
    gb, op = thesis
    L_CD = float(gb.stages[0].geometry().L_CD)
    depths = jnp.array([0.0, 0.04, 0.1]) * L_CD

    def run(depth):
        g = eqx.tree_at(lambda g: g.stages[0].wear_depth, gb, depth)
        return gj.mesh_lines(gj.simulate(g, op, **SHORT)).harmonics

    batched = jax.vmap(run)(depths)
    looped = jnp.stack([run(d) for d in depths])
    np.testing.assert_allclose(np.asarray(batched), np.asarray(looped), rtol=1e-9)
    # wear changes the response
    assert float(jnp.max(jnp.abs(batched[0] - batched[2]))) > 1e-3 * float(jnp.max(batched[0]))


@pytest.mark.slow
@pytest.mark.parametrize("sensor_filter", ["none", "sinc2"])
def test_reverse_gradient_where_samples_fall_on_step_ends(thesis, sensor_filter):
    """0.002 s + 0.0101 s at 50 kHz with 5 us steps: every sample falls on a step end, where
    diffrax's checkpointed adjoint returned a gradient 11 % off (sum of the squared
    translations) unless the samples are kept off the step ends (`simulate._saved_times`);
    `jax.grad` (both reverse adjoints) then equals `jax.jacfwd` to 1e-9."""
    gb, op = thesis
    kw = dict(duration=0.0101, settle=0.002, dt=5e-6, sensor_filter=sensor_filter)

    def f(xi, adjoint):
        g = eqx.tree_at(lambda g: g.stages[0].damping_ratio, gb, xi)
        r = gj.simulate(g, op, adjoint=adjoint, **kw)
        return jnp.sum(r.q[:, 6:] ** 2) * 1e12 + gj.mesh_lines(r).harmonics[0, 1]

    fwd = float(jax.jacfwd(lambda x: f(x, "forward"))(0.05))
    for adjoint in ("auto", "reverse"):
        assert float(jax.grad(lambda x: f(x, adjoint))(0.05)) == pytest.approx(fwd, rel=1e-9), adjoint


@pytest.mark.slow
def test_sinc2_sensor_under_grad_and_vmap(thesis):
    """`simulate(sensor_filter="sinc2")`: `jax.grad` of a mesh line in the mesh damping ratio
    equals central differences, and `jax.vmap` over wear depths equals a loop."""
    gb, op = thesis

    def line(theta, depth=0.0):
        g = eqx.tree_at(lambda g: (g.stages[0].damping_ratio, g.stages[0].wear_depth), gb, (theta, depth))
        return gj.mesh_lines(gj.simulate(g, op, sensor_filter="sinc2", **SHORT)).harmonics[0, 1]

    f = jax.jit(line)
    xi, h = 0.05, 1e-4
    fd = (f(xi + h) - f(xi - h)) / (2 * h)
    assert float(jax.grad(f)(xi)) == pytest.approx(float(fd), rel=2e-3)
    depths = jnp.array([0.0, 1e-4])
    batched = jax.vmap(lambda d: line(xi, d))(depths)
    np.testing.assert_allclose(np.asarray(batched), [float(f(xi, d)) for d in depths], rtol=1e-9)
    assert abs(float(batched[1] / batched[0]) - 1) > 1e-3  # wear changes the line


@pytest.mark.parametrize("kw", [dict(duration=0.004, settle=0.0021, dt=5e-6, sensor_filter="none"),  # settle off the grid
                                dict(duration=0.0041, settle=0.0013, dt=4.3e-6, fs=13000.0,  # samples between steps
                                     sensor_filter="none"),
                                dict(duration=0.004, settle=0.0021, dt=5e-6, sensor_filter="sinc2")])
def test_simulate_in_pieces_equals_one_run(thesis, kw):
    """`simulate(progress=True)` runs in pieces (one call each, for a progress bar without
    host callbacks): the same steps at the same times, so the same response to rounding;
    25 pieces here, with uneven step counts and samples that fall on and between piece ends."""
    from gearjax.model import simulate as S

    gb, op = thesis
    one = gj.simulate(gb, op, **kw)
    fs = kw.get("fs", 1.0 / (4.0 * kw["dt"]))
    n_out = int(round(kw["duration"] * fs))
    pieces = S._simulate_pieces(gb, op, jnp.zeros(37), n_out=n_out, fs=fs, settle=kw["settle"], dt=kw["dt"],
                                init="loaded", form="fused", sensor_filter=one.sensor_filter, pieces=25)
    assert int(pieces.status) == 0 and pieces.sensor.shape == one.sensor.shape
    np.testing.assert_array_equal(np.asarray(pieces.t), np.asarray(one.t))
    np.testing.assert_allclose(np.asarray(pieces.q), np.asarray(one.q), rtol=0, atol=1e-15)
    scale = float(np.max(np.abs(np.asarray(one.sensor))))
    np.testing.assert_allclose(np.asarray(pieces.sensor), np.asarray(one.sensor), rtol=0, atol=1e-9 * scale)
    # the public switch takes that path, and reports a failure as the one run does
    with pytest.raises(gj.SimulationError, match="max_steps"):
        gj.simulate(gb, op, **kw, max_steps=10, progress=True)
