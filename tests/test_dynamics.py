"""Equations of motion and simulation: energy balance, scipy reference, JAX transformations."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import gearjax as gj
from gearjax.model.dynamics import N_STATE, build_model, static_equilibrium, total_energy, vector_field
from gearjax.model.simulate import RK4


def conservative(gb):
    """No friction, no damping, constant stiffness, no motor feedback."""
    gb = eqx.tree_at(lambda g: g.friction, gb, gj.NoFriction())
    gb = eqx.tree_at(lambda g: g.mesh_stiffness, gb, gj.MeanStiffness())
    gb = eqx.tree_at(lambda g: (g.stages[0].damping_ratio, g.stages[1].damping_ratio), gb, (0.0, 0.0))
    gb = eqx.tree_at(lambda g: [b.damping for b in g.bearings], gb, [jnp.zeros(3)] * 4)
    gb = eqx.tree_at(lambda g: [s.damping for s in g.shafts], gb, [0.0] * 3)
    return eqx.tree_at(lambda g: g.motor.bandwidth, gb, 0.0)


def perturbed_state(model, scale=1.0):
    rng = np.random.default_rng(3)
    y0 = np.zeros(N_STATE)
    y0[:18] = np.asarray(static_equilibrium(model))
    y0[18:24] += scale * rng.normal(0, 0.05, 6)  # rad/s
    y0[24:36] += scale * rng.normal(0, 2e-3, 12)  # m/s
    return jnp.asarray(y0)


def test_energy_conserved_without_friction_and_damping(thesis):
    gb, op = thesis
    op0 = gj.OperatingPoint(speed=op.speed, load_torque=0.0, oil_temperature=op.oil_temperature)
    m = build_model(conservative(gb), op0)
    y0 = perturbed_state(m)
    ts = jnp.linspace(0, 0.02, 201)
    sol = diffrax.diffeqsolve(diffrax.ODETerm(vector_field), RK4(), 0.0, 0.02, 1e-6, y0, args=m,
                              saveat=diffrax.SaveAt(ts=ts), max_steps=30000)
    E = jax.vmap(lambda t, y: total_energy(m, t, y))(ts, sol.ys)
    E_nominal = 0.5 * float(jnp.sum(m.mass[:6] * m.omega_nom**2))
    E_vib = float(E[0]) - E_nominal
    assert E_vib > 1e-4  # the perturbation carries energy
    # stated tolerance: energy drift below 1e-6 of the vibrational energy over 0.02 s
    assert float(jnp.max(jnp.abs(E - E[0]))) < 1e-6 * E_vib


def test_unrolled_rk4_equals_the_tableau_rk4(thesis):
    """RK4Unrolled (what simulate uses) against diffrax's tableau RK4, EHL friction, saved
    between steps too (the dense output)."""
    from gearjax.model.dynamics import initial_state
    from gearjax.model.simulate import RK4Unrolled

    gb, op = thesis
    m = build_model(gb, op)
    ts = jnp.linspace(0.0, 0.03, 211)  # not on the step grid

    def run(solver):
        return diffrax.diffeqsolve(diffrax.ODETerm(vector_field), solver, 0.0, 0.03, 5e-6, initial_state(m), args=m,
                                   saveat=diffrax.SaveAt(ts=ts), max_steps=7000).ys

    a, b = run(RK4Unrolled()), run(RK4())
    scale = float(jnp.max(jnp.abs(b[:, 6:18])))
    assert scale > 1e-7
    np.testing.assert_allclose(a[:, 6:18], b[:, 6:18], rtol=0, atol=1e-13 * scale)
    # rates: the two sum the stages in a different order, and the rounding differences grow
    # along the run (1.1e-12 of the largest rate after 0.05 s, 2.3e-15 for the translations)
    np.testing.assert_allclose(a[:, 18:36], b[:, 18:36], rtol=0, atol=1e-11 * float(jnp.max(jnp.abs(b[:, 18:36]))))


def test_friction_and_damping_dissipate(thesis):
    gb, op = thesis
    op0 = gj.OperatingPoint(speed=op.speed, load_torque=0.0, oil_temperature=op.oil_temperature)
    base = conservative(gb)
    damped = eqx.tree_at(lambda g: (g.stages[0].damping_ratio, g.stages[1].damping_ratio), base, (0.05, 0.05))
    m = build_model(damped, op0)
    y0 = perturbed_state(m)
    ts = jnp.linspace(0, 0.01, 11)
    sol = diffrax.diffeqsolve(diffrax.ODETerm(vector_field), RK4(), 0.0, 0.01, 1e-6, y0, args=m,
                              saveat=diffrax.SaveAt(ts=ts), max_steps=20000)
    E = jax.vmap(lambda t, y: total_energy(m, t, y))(ts, sol.ys)
    assert bool(jnp.all(jnp.diff(E) < 0))


def test_linear_case_matches_scipy_dop853(thesis):
    gb, op = thesis
    lin = eqx.tree_at(lambda g: g.friction, gb, gj.NoFriction())
    lin = eqx.tree_at(lambda g: g.mesh_stiffness, lin, gj.MeanStiffness())
    m = build_model(lin, op)
    y0 = perturbed_state(m, scale=0.3)
    offset = y0 - jnp.concatenate([static_equilibrium(m), jnp.zeros(19)])
    resp = gj.simulate(lin, op, duration=0.01, settle=0.0, dt=2.5e-6, fs=100e3, y0_offset=offset)
    # scipy integrates the same (linear, constant-coefficient) equations y' = A y + c
    A = np.asarray(jax.jacfwd(lambda y: vector_field(0.0, y, m))(jnp.zeros(N_STATE)))
    c = np.asarray(vector_field(0.0, jnp.zeros(N_STATE), m))
    ref = solve_ivp(lambda t, y: A @ y + c, (0.0, 0.01), np.asarray(y0), method="DOP853",
                    t_eval=np.asarray(resp.t), rtol=1e-12, atol=1e-16)
    q_ref = ref.y[:18].T
    q = np.asarray(resp.q)
    # translations (m): deviation from equilibrium ~1e-7 m; agreement to 1e-4 of it
    dev = np.abs(q_ref[:, 6:] - np.asarray(static_equilibrium(m))[6:]).max()
    assert np.abs(q[:, 6:] - q_ref[:, 6:]).max() < 1e-4 * dev
    np.testing.assert_allclose(q[:, :6], q_ref[:, :6], atol=1e-4 * np.abs(q_ref[:, :6] - q_ref[0, :6]).max())


def test_linear_matrices_match_hand_assembly(thesis):
    """The stiffness matrix seen by the solver equals an independent numpy assembly."""
    gb, op = thesis
    lin = eqx.tree_at(lambda g: g.mesh_stiffness, eqx.tree_at(lambda g: g.friction, gb, gj.NoFriction()), gj.MeanStiffness())
    m = build_model(lin, op)
    A = np.asarray(jax.jacfwd(lambda y: vector_field(0.0, y, m))(jnp.zeros(N_STATE)))
    K_solver = -A[18:36, :18] * np.asarray(m.mass)[:, None]
    K = np.zeros((18, 18))
    for k, (a, b) in enumerate(((0, 1), (2, 3), (4, 5))):
        ks = float(gb.shafts[k].stiffness)
        K[np.ix_([a, b], [a, b])] += ks * np.array([[1, -1], [-1, 1]])
    for i, br in enumerate(gb.bearings):
        for ax in range(3):
            K[6 + 3 * i + ax, 6 + 3 * i + ax] += float(br.stiffness[ax])
    for j, s in enumerate(gb.stages):
        g = s.geometry()
        vec = np.zeros(18)
        ip, ig = (1, 2) if j == 0 else (3, 4)
        bp, bg = 2 * j, 2 * j + 1
        t = s.hand * np.tan(float(g.beta_b))
        vec[ip], vec[ig] = float(g.r_bp), -float(g.r_bg)
        vec[6 + 3 * bp + 1], vec[6 + 3 * bg + 1] = 1.0, -1.0
        vec[6 + 3 * bp + 2], vec[6 + 3 * bg + 2] = t, -t
        k_mesh = float(s.stiffness_density) * float(g.eps_a * s.b / jnp.cos(g.beta_b))
        K += k_mesh * np.outer(vec, vec)
    np.testing.assert_allclose(K_solver, K, rtol=1e-12, atol=1e-6)


def test_simulate_steady_speed_and_finite(thesis):
    gb, op = thesis
    r = gj.simulate(gb, op, duration=0.05, settle=0.02)
    assert int(r.status) == 0
    assert np.all(np.isfinite(np.asarray(r.sensor)))
    # the PI controller holds the input speed: speed fluctuation << 1 %
    assert float(jnp.max(jnp.abs(r.v[:, 0]))) < 0.01 * float(op.speed)
    # the mean stage-1 mesh force carries the input torque: r_bp1 mean(F_1) ~ T_L i (+ friction losses)
    from gearjax.model.dynamics import stage_state

    m = build_model(gb, op)
    F = jax.vmap(lambda t, q, v: stage_state(m, 0, t, q, v).force)(r.t, r.q, r.v)
    T_in = float(op.load_torque * gb.speed_ratios()[-1])
    # measured ratio 1.012: the stage-1 mesh also carries the friction losses downstream
    assert float(gb.stages[0].geometry().r_bp * jnp.mean(F)) == pytest.approx(T_in, rel=0.03)
    assert r.dof("y_p1").shape == r.t.shape


def test_simulate_divergence_raises(thesis):
    gb, op = thesis
    with pytest.raises(gj.SimulationError, match="diverged.*reduce dt"):
        gj.simulate(gb, op, duration=0.01, settle=0.0, dt=2e-4, fs=5e3)


def test_simulate_max_steps_raises(thesis):
    gb, op = thesis
    with pytest.raises(gj.SimulationError, match="max_steps=50 to t=.*hit max_steps"):
        gj.simulate(gb, op, duration=0.01, settle=0.0, dt=2e-5, fs=5e3, max_steps=50)


def test_simulate_failure_without_throw_reports_status_no_nan(thesis):
    gb, op = thesis
    r = gj.simulate(gb, op, duration=0.01, settle=0.0, dt=2e-4, fs=5e3, throw=False)
    assert int(r.status) == 1
    # every output of a failed run is zero, not only the state: nothing reads as a result
    for name in ("q", "v", "acceleration", "sensor"):
        assert np.all(np.asarray(getattr(r, name)) == 0.0), name


def test_invalid_traced_input_is_its_own_status(thesis):
    """A NaN or an impossible wear that reaches the model traced (vmap, jit) passes the
    eager checks; it is reported as invalid input, point by point with throw=False, and
    not as divergence with advice to reduce dt."""
    from gearjax.model.simulate import Status, invalid_input

    gb, op = thesis
    for g in (gb, gj.with_manufacturing_errors(gb, 6, 0), gj.with_wear(gb, 0.05)):
        assert not bool(invalid_input(g, op))

    def run(w, throw=False):
        g = eqx.tree_at(lambda g: g.stages[0].wear_depth, gb, w)
        r = gj.simulate(g, op, duration=0.004, settle=0.0, throw=throw)
        return r.sensor if throw else r  # under jit the check rides on the sensor signal

    L = float(gb.stages[0].geometry().L_CD)
    batch = jax.jit(jax.vmap(run))(jnp.array([0.0, np.nan, -1e-6, L, 0.01 * L]))
    assert batch.status.tolist() == [0, 3, 3, 3, 0]
    # the batch names its failed points
    with pytest.raises(gj.SimulationError, match=r"3 of 5 simulations of the batch failed: batch index 1: it was given "
                       r"invalid input.*; batch index 2: .*; batch index 3: "):
        gj.check_batch(batch)
    ok = jax.tree.map(lambda x: x[::4], batch)
    assert gj.check_batch(ok) is ok
    assert Status(3).name == "invalid_input"
    with pytest.raises(Exception, match="simulation failed: it was given invalid input: a traced parameter is NaN"):
        jax.block_until_ready(jax.jit(lambda w: run(w, throw=True))(jnp.nan))


def test_simulate_failure_raises_under_jit(thesis):
    gb, op = thesis

    @eqx.filter_jit
    def run(gb):
        return gj.simulate(gb, op, duration=0.01, settle=0.0, dt=2e-4, fs=5e3).sensor

    with pytest.raises(Exception, match="simulation failed"):
        jax.block_until_ready(run(gb))


@pytest.mark.parametrize("kwargs,match", [
    (dict(dt=2e-3), "dt = 0.002 s is far too large"), (dict(dt=-1e-6), "dt = -1e-06"),
    (dict(fs=1e6), "fs = 1000000.0 Hz samples faster"), (dict(solver="euler"), "solver = 'euler' is not known"),
    (dict(duration=0.0), "duration = 0.0"), (dict(adaptive=True), "no error estimate"),
    (dict(y0_offset=np.zeros(5)), "y0_offset has shape"),
])
def test_simulate_option_errors(thesis, kwargs, match):
    gb, op = thesis
    with pytest.raises(ValueError, match=match):
        gj.simulate(gb, op, **({"duration": 0.01} | kwargs))


def test_operating_point_errors():
    with pytest.raises(ValueError, match="speed_rpm = -5"):
        gj.OperatingPoint.from_human(-5, 100, 60)
    with pytest.raises(ValueError, match="oil_temp_c = 400"):
        gj.OperatingPoint.from_human(1000, 100, 400)
    with pytest.raises(ValueError, match="load_nm = nan"):
        gj.OperatingPoint.from_human(1000, float("nan"), 60)


@pytest.mark.slow
def test_component_errors_name_the_value():
    """Parts built in Python are checked as the gearbox file's are: an unstable drive, an
    infinite shaft, a friction coefficient outside [0, 1] and a sensor that reads nothing
    (all-zero or NaN weights) are errors, not a plausible or NaN result."""
    from gearjax.model.gearbox import Motor, Sensor, Shaft

    for make, msg in [(lambda: Motor(bandwidth=-1.0), r"motor.bandwidth = -1.0 rad/s is out of range"),
                      (lambda: Motor(inertia=0.0), "motor.inertia = 0.0 kg m"),
                      (lambda: Shaft(float("inf"), 1.0), "shaft.stiffness = inf N m/rad is not allowed"),
                      (lambda: Shaft(1e4, -1.0), r"shaft.damping = -1.0 N m s/rad is out of range"),
                      (lambda: gj.ConstantFriction(mu=-0.1), r"ConstantFriction.mu = -0.1 is out of range: allowed \[0.0, 1.0\]"),
                      (lambda: gj.ConstantFriction(mu=40.0), "ConstantFriction.mu = 40.0 is out of range"),
                      (lambda: Sensor(np.zeros(12)), "sensor.weights are all 0: the sensor would read nothing"),
                      (lambda: Sensor(np.full(12, np.nan)), "sensor.weights = .* must be finite"),
                      (lambda: Sensor(gain=0.0), "sensor.gain = 0.0 is not allowed")]:
        with pytest.raises(ValueError, match=msg):
            make()
    # traced values pass through (checked where they are concrete)
    assert float(jax.jit(lambda mu: gj.ConstantFriction(mu=mu).mu)(0.1)) == 0.1


def test_loaded_initial_state_shortens_the_start_up_transient(thesis):
    """init="loaded" includes the mean friction loads in the starting equilibrium and presets
    the speed controller; the drive then need not find the loss torque through its 2 Hz loop."""
    gb, op = thesis
    dev = {}
    for init in ("static", "loaded"):
        r = gj.simulate(gb, op, duration=0.2, settle=0.0, init=init)
        dev[init] = float(np.max(np.abs(np.asarray(r.v)[:, 0])))  # motor speed error (rad/s)
    assert dev["loaded"] < 0.2 * dev["static"], dev
    with pytest.raises(ValueError, match="init = 'warm' is not known"):
        gj.simulate(gb, op, duration=0.01, init="warm")


def _spur_version(stage, beta=0.0):
    """The stage with beta = 0 (and a profile shift that avoids interference); `beta`
    another helix angle with the same changes."""
    import inspect

    kw = {nm: getattr(stage, nm) for nm in inspect.signature(type(stage).__init__).parameters
          if nm != "self" and hasattr(stage, nm)}
    kw.update(beta=beta, n_pairs=None, hand=1, x_p=0.4, x_g=-0.4, r_a_p=None, r_a_g=None)
    pos = [kw.pop(k) for k in ("z_p", "z_g", "m_n", "beta", "b", "mass_p", "mass_g")]
    return type(stage)(*pos, **kw)


def _fused_cases(gb):
    cases = {
        "ehl": gb,
        "constant": eqx.tree_at(lambda g: g.friction, gb, gj.ConstantFriction(mu=0.05)),
        "none": eqx.tree_at(lambda g: g.friction, gb, gj.NoFriction()),
        "wear": gj.with_wear(gj.with_wear(gb, 0.05), 0.03, stage=2, gear="gear"),
        "breakage_gear_stage2": gj.with_breakage(gb, gj.ToothBreakage(0.3, "triangular", "gear", 1), stage=2),
        "spur_stage1": eqx.tree_at(lambda g: g.stages[0], gb, _spur_version(gb.stages[0])),
        "spur_both": eqx.tree_at(lambda g: g.stages, gb, tuple(_spur_version(s) for s in gb.stages)),
    }
    for mode in ("rectangular", "triangular", "slice"):
        cases[f"breakage_{mode}"] = gj.with_breakage(gb, gj.ToothBreakage(0.4, mode, "pinion", 2), stage=1)
    # the friction integral per stage (`n_nodes`) on the same boxes
    nodes = {"ehl": gj.XuKahramanEHL(n_nodes=10), "constant": gj.ConstantFriction(mu=0.05, n_nodes=10)}
    for name in ("ehl", "constant", "wear", "breakage_gear_stage2", "spur_stage1", "spur_both", "breakage_slice"):
        fr = nodes["constant" if name == "constant" else "ehl"]
        cases[f"{name}_nodes"] = eqx.tree_at(lambda g: g.friction, cases[name], fr)
    return cases


def test_fused_forces_equal_the_per_stage_assembly(thesis):
    """`generalized_forces` evaluates both stages' pairs, flanks and Gauss points as one
    array; it must give what the readable per-stage form gives (`stage_state` and
    `mesh_forces`), for every friction model, wear, every breakage mode and spur stages.
    Measured: 1.4e-12 at worst (spur stage 2, the component relative to itself)."""
    from gearjax.model.dynamics import generalized_forces, generalized_forces_by_stage

    gb, op = thesis
    rng = np.random.default_rng(0)
    for name, g in _fused_cases(gb).items():
        m = build_model(g, op)
        q0 = np.asarray(static_equilibrium(m))
        for _ in range(6):
            q = q0 + rng.normal(size=18) * np.r_[np.full(6, 1e-4), np.full(12, 1e-7)]
            v = rng.normal(size=18) * np.r_[np.full(6, 0.1), np.full(12, 1e-4)]
            t = rng.uniform(0.0, 0.05)
            a = np.asarray(generalized_forces_by_stage(m, t, q, v, 0.01))
            b = np.asarray(generalized_forces(m, t, q, v, 0.01))
            np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-12 * np.abs(a).max(), err_msg=name)


def test_helix_angle_traced_to_zero_is_the_spur_stage(thesis):
    """A helix angle set to 0 after construction (`tree_at`, a sweep, a gradient) leaves a
    stage that is not marked spur but has B = 0 and sin(beta_b) = 0; its contact lines
    must be the spur lines, not 0/0. Against a stage built as spur (`_spur_version`),
    with and without grade-6 errors (lead slopes included), fused and per stage, and the
    gradient in beta at 0 finite."""
    from gearjax.model.dynamics import generalized_forces, generalized_forces_by_stage

    gb, op = thesis
    spur = _spur_version(gb.stages[0])
    # the same stage built helical (a helix angle of 1e-9 rad derives the same teeth), then
    # its helix angle set to exactly 0 as a leaf
    nearly = eqx.tree_at(lambda s: s.beta, _spur_version(gb.stages[0], 1e-9), 0.0)
    assert spur.spur and not nearly.spur and float(nearly.geometry().B) == 0.0
    rng = np.random.default_rng(3)
    for errors in (False, True):
        pair = [eqx.tree_at(lambda g: g.stages[0], gb, s) for s in (spur, nearly)]
        if errors:
            pair = [gj.with_manufacturing_errors(g, 6, 0) for g in pair]
        ms = [build_model(g, op) for g in pair]
        q0 = np.asarray(static_equilibrium(ms[0]))
        for _ in range(4):
            q = q0 + rng.normal(size=18) * np.r_[np.full(6, 1e-4), np.full(12, 1e-7)]
            v = rng.normal(size=18) * np.r_[np.full(6, 0.1), np.full(12, 1e-4)]
            t = rng.uniform(0.0, 0.05)
            ref = np.asarray(generalized_forces(ms[0], t, q, v, 0.01))
            for f in (generalized_forces, generalized_forces_by_stage):
                got = np.asarray(f(ms[1], t, q, v, 0.01))
                np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max(), err_msg=str(errors))

    def force(beta):
        g = eqx.tree_at(lambda g: g.stages[0].beta, gb, beta)
        m = build_model(g, op)
        return jnp.sum(generalized_forces(m, 0.013, static_equilibrium(m), jnp.zeros(18), 0.0)[1:5] ** 2)

    assert np.isfinite(float(jax.jit(force)(0.0)))
    assert np.isfinite(float(jax.jit(jax.grad(force))(0.0)))


def test_simulate_forms_agree_and_bad_form_is_named(thesis):
    """`simulate(form=...)` picks the fused or the per-stage equations of motion; the
    trajectories agree to rounding (measured 3e-15 of the largest translation)."""
    gb, op = thesis
    kw = dict(duration=0.002, settle=0.0, dt=5e-6)
    a = gj.simulate(gb, op, form="fused", **kw)
    b = gj.simulate(gb, op, form="by_stage", **kw)
    scale = float(np.abs(np.asarray(a.q[:, 6:])).max())
    assert float(np.abs(np.asarray(a.q - b.q)).max()) < 1e-11 * scale
    np.testing.assert_allclose(np.asarray(a.sensor), np.asarray(b.sensor), rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="form = 'fast' is not known"):
        gj.simulate(gb, op, form="fast", **kw)


def test_check_batch_names_the_failed_index_under_jit():
    """Traced, `check_batch` names the first failed point of a batch (flat or nested) and
    its failure; a batch with none passes its values through."""
    from gearjax.model.simulate import Response

    def response(status):
        status = jnp.asarray(status)
        z = jnp.zeros(status.shape + (4,))
        return Response(z, z, z, z, z, z, jnp.zeros(status.shape + (2,)), jnp.zeros(status.shape + (3,)), status,
                        fs=1.0)

    checked = jax.jit(lambda st: gj.check_batch(response(st)).sensor)
    assert float(jnp.sum(checked(jnp.zeros(6, int)))) == 0.0
    with pytest.raises(Exception, match=r"simulation failed at batch index 4: it diverged"):
        jax.block_until_ready(checked(jnp.array([0, 0, 0, 0, 1, 2])))
    with pytest.raises(Exception, match=r"simulation failed at batch index 2: it hit max_steps"):
        jax.block_until_ready(checked(jnp.array([0, 0, 2, 0, 1, 0])))
    with pytest.raises(Exception, match=r"simulation failed at batch index \(1, 0\): it was given invalid input"):
        jax.block_until_ready(checked(jnp.array([[0, 0, 0], [3, 1, 0]])))
    # a batch too large for one message per point says what failed, not where
    import gearjax.model.simulate as S

    old, S.MAX_NAMED_POINTS = S.MAX_NAMED_POINTS, 4
    try:
        with pytest.raises(Exception, match=r"simulation failed at some point of a batch of 6: it diverged"):
            jax.block_until_ready(jax.jit(lambda st: gj.check_batch(response(st)).sensor)(jnp.array([0, 0, 0, 0, 1, 0])))
    finally:
        S.MAX_NAMED_POINTS = old
