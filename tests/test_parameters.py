"""The parameter registry: every name the gearbox file, the command line, sweeps and
calibration accept is in it, with one unit and one bound, and each entry round-trips
through all four (the gearbox file's value reads back through the registry, under `jit`
where the value is traced)."""

import argparse
from pathlib import Path

import equinox as eqx
import jax
import numpy as np
import pytest

import gearjax as gj
from gearjax import parameters as P
from gearjax.cli import _load, main
from gearjax.files.gearbox_file import GearboxFileError, gearbox_from_dict, read_gearbox_file, set_values
from gearjax.files.targets import targets_from_rows
from gearjax.workflows.calibrate import Problem
from gearjax.workflows.sweep import CATEGORIES, SweepError, plan

BASE = read_gearbox_file()
GB, OP = gj.load_gearbox()
TRACED = P.traced()
FITTABLE = P.fittable()
# entries of the 'mixed' friction model: their tests run on the thesis gearbox with that model
MIXED = ("boundary_mu", "starvation", "starvation_exponent")
GB_MIXED, _ = gearbox_from_dict(set_values(BASE, {"friction_model": "mixed"}))


def gb_for(name):
    return GB_MIXED if name in MIXED else GB


def other_value(p):
    """A valid value of `p` different from the thesis gearbox's."""
    v = float(p.value(gb_for(p.name), OP))
    new = v * 1.1 if v != 0 else (0.05 if not p.lo else p.lo + 0.5)  # a quality grade starts at 1
    assert p.check(new) is not None and new != v
    return new


def test_every_entry_has_one_unit_and_one_bound():
    assert len(set(P.REGISTRY)) == len(P.REGISTRY)
    for n, p in P.REGISTRY.items():
        assert p.name == n and p.unit and p.description
        assert p.kind in P.KINDS
        if p.traced or p.kind in ("int", "num", "pos"):
            assert p.lo is not None and p.hi is not None and p.lo < p.hi, n
        if p.fit == "logit" and p.fit_range is not None:
            assert p.lo <= p.fit_range[0] < p.fit_range[1] <= p.hi, n
        if p.fit == "logit" and p.fit_range is None:  # fitted within the gearbox file's [ranges] only
            assert p.geometry, n
            with pytest.raises(ValueError, match=r"\[ranges\]"):
                p.to_value(0.0)
        if p.stage in (1, 2):  # the stage's twin and the both-stage entry say the same
            base = n.rsplit("_", 1)[0]
            twin, both = P.REGISTRY[f"{base}_{3 - p.stage}"], P.REGISTRY[base]
            assert (twin.unit, twin.lo, twin.hi, twin.fit) == (p.unit, p.lo, p.hi, p.fit)
            assert (both.unit, both.lo, both.hi, both.fit, both.key) == (p.unit, p.lo, p.hi, p.fit, None)


def test_the_gearbox_files_keys_are_the_registrys():
    """Every key of the embedded file is a registry key, and a key that is not raises."""
    schema = P.file_schema()
    for k in BASE:
        assert k in schema[""] or k in schema, k
    for sec, table in BASE.items():
        if isinstance(table, dict):
            assert set(table) <= set(schema[sec]), sec
    for st in BASE["stage"]:
        assert set(st) <= set(schema["stage"])
    d = set_values(BASE, {})
    d["stage"][0]["wear_depth_um"] = 10.0  # a key of earlier versions: the message names its successor
    with pytest.raises(GearboxFileError, match="wear_depth_um is now wear_ratio"):
        gearbox_from_dict(d)


@pytest.mark.parametrize("name", [n for n in TRACED if P.get(n).key is not None or P.get(n).stage == 0])
def test_round_trip_through_the_file_and_the_cli(name):
    p = P.get(name)
    v = other_value(p)
    extra = {"friction_model": "mixed"} if name in MIXED else {}
    gb, op = gearbox_from_dict(set_values(BASE, {**extra, name: v}))
    assert float(p.value(gb, op)) == pytest.approx(v, rel=1e-12)
    if p.stage == 0:  # both stages, one value
        for j in (1, 2):
            assert float(P.get(f"{name}_{j}").value(gb, op)) == pytest.approx(v, rel=1e-12)
    args = argparse.Namespace(command="geometry", config=None,
                              set=[f"{k}={x!r}" for k, x in extra.items()] + [f"{name}={v!r}"])
    gb_cli, op_cli = _load(args)
    assert float(p.value(gb_cli, op_cli)) == pytest.approx(v, rel=1e-12)
    # every other leaf is as it was (by path: a breakage severity adds the breakage's leaf, an
    # error of an exact gear the gear's `GearErrors`, a quality grade those of both gears)
    new = {jax.tree_util.keystr(k): v for k, v in jax.tree_util.tree_flatten_with_path((gb, op))[0]}
    old = {jax.tree_util.keystr(k): v for k, v in jax.tree_util.tree_flatten_with_path((gb_for(name), OP))[0]}
    changed = {k for k in old if not np.array_equal(np.asarray(new[k]), np.asarray(old[k]))}
    if p.geometry:  # the file derives these from the geometry when it builds the gearbox (fits and sweeps hold them)
        derived = ("inertia_p", "inertia_g", "stiffness_density", "bore_radius_p", "bore_radius_g", "wear_depth",
                   "wear_depth_gear")
        changed = {k for k in changed if not k.endswith(derived)}
    assert len(changed) <= 2, changed
    added = set(new) - set(old)
    assert len(added) <= 2 or all(".errors_" in k for k in added), added


@pytest.mark.parametrize("name", [n for n in P.REGISTRY if not P.get(n).traced and P.get(n).key is not None])
def test_file_only_entries_are_accepted_by_the_file_and_the_cli(name):
    """Values fixed when the gearbox is built (tooth numbers, geometry, strings, arrays):
    the file takes them and `--set` writes them in, and sweeps and fits refuse them (a sweep
    category, `oil_grade`, takes its names instead)."""
    p = P.get(name)
    table = BASE if p.section == "" else (BASE["stage"][p.stage - 1] if p.section == "stage" else BASE[p.section])
    v = table.get(p.key, p.default)
    if v is None:  # derived when the file leaves it out: write the derived value back
        v = _derived(p)
    base = set_values(BASE, {})
    if name == "bearing_damping_ns_per_m":  # in place of the damping ratio that gave them (the file takes one)
        del base["bearings"]["damping_ratio"]
    gb, _ = gearbox_from_dict(set_values(base, {name: v}))
    if name == "bearing_damping_ns_per_m":
        for b, b0 in zip(gb.bearings, GB.bearings):
            np.testing.assert_array_equal(np.asarray(b.damping), np.asarray(b0.damping))
    if p.key in ("tip_radius_pinion_mm", "tip_radius_gear_mm", "pairs_tracked"):  # the same gearbox as derived
        g0, g1 = GB.stages[p.stage - 1].geometry(), gb.stages[p.stage - 1].geometry()
        assert float(g1.L_CD) == pytest.approx(float(g0.L_CD), rel=1e-12)
        assert gb.stages[p.stage - 1].n_pairs == GB.stages[p.stage - 1].n_pairs
    if name in CATEGORIES:  # a sweep category takes its names (tests/test_sweep.py), never a number
        with pytest.raises(SweepError, match=f"{name}: .* 1.0 is not known"):
            plan(grid={name: [1.0]})
    else:
        with pytest.raises(SweepError, match="cannot be swept"):
            plan(grid={name: [1.0]})
    with pytest.raises(ValueError, match="cannot be fitted"):
        Problem(GB, _targets(), name)


def _derived(p):
    """The value the gearbox derives for a file key left out of the embedded file."""
    if p.key in ("tip_radius_pinion_mm", "tip_radius_gear_mm"):
        g = GB.stages[p.stage - 1].geometry()
        return float(g.r_ap if p.key == "tip_radius_pinion_mm" else g.r_ag) * 1e3
    if p.key == "pairs_tracked":
        return GB.stages[p.stage - 1].n_pairs
    if p.key == "damping_ns_per_m":
        return [[float(c) for c in b.damping] for b in GB.bearings]
    if p.kind == "teeth":  # an exact gear: zero deviations, unit wear factors
        st = GB.stages[p.stage - 1]
        return [1.0 if p.key.startswith("wear_factor") else 0.0] * (st.z_p if "_pinion" in p.key else st.z_g)
    raise AssertionError(f"no derived value known for {p.name}")


def _targets():
    rows = [{"speed_rpm": 1485.0, "load_nm": 316.0, "oil_temp_c": 60.0, "stage": 1, "harmonic": 1, "sideband": 0,
             "amplitude": 1.0}]
    return targets_from_rows(rows, "registry test")


def _check_set(p, gb, op, v, rel=1e-12):
    if p.relative:  # a factor on the gearbox as given: the leaves it sets are scaled by v
        G = gb_for(p.name)
        spec = P.filter_spec(G, OP, [p.name])
        for new, old, on in zip(jax.tree.leaves((gb, op)), jax.tree.leaves((G, OP)), jax.tree.leaves(spec)):
            np.testing.assert_allclose(np.asarray(new), v * np.asarray(old) if on else np.asarray(old), rtol=rel)
    else:
        assert float(p.value(gb, op)) == pytest.approx(v, rel=rel)


@pytest.mark.parametrize("name", TRACED)
def test_round_trip_through_a_sweep_point(name):
    """`sweep` validates the name and bounds (`plan`) and sets each point with
    `parameters.apply`, traced under `jit`."""
    p = P.get(name)
    v = other_value(p)
    pl = plan(grid={name: [v]})
    assert pl.names == (name,) and pl.values[0, 0] == v
    gb, op = jax.jit(lambda x: P.apply(gb_for(name), OP, {name: x}))(v)
    _check_set(p, gb, op, v)
    with pytest.raises(SweepError, match=f"{name} = .* is not allowed: it must lie in"):
        plan(grid={name: [p.hi * 2 + 1]})


@pytest.mark.parametrize("name", FITTABLE)
def test_round_trip_through_a_calibration(name):
    """A calibration of `name` maps a value to its unconstrained coordinate and back, and
    its model (traced under `jit`) carries it."""
    p = P.get(name)
    v = other_value(p)
    gb = gb_for(name)
    if p.geometry:  # fitted within the gearbox file's range, which sizes the contact pairs
        v0 = [float(P.get(n).value(gb, OP)) for n in ([f"{name}_1", f"{name}_2"] if p.stage == 0 else [name])]
        gb, _ = gearbox_from_dict({**BASE, "ranges": {name: [0.95 * min(v0), 1.15 * max(v0)]}})
        v = 1.1 * min(v0)
    prob = Problem(gb, _targets(), name)
    theta = prob.theta_of({name: v})
    assert float(prob.physical(theta)[name]) == pytest.approx(v, rel=1e-9)
    _check_set(p, jax.jit(prob.model)(theta), OP, v, rel=1e-9)
    assert prob.start[name] >= p.start_floor


def test_not_fitted_entries_are_the_operating_point_and_derived_ones():
    not_fitted = [n for n in TRACED if n not in FITTABLE]
    # the quality grade is swept (it scales a random draw), not fitted: a fit sets the
    # deviations it draws (runout, phase) by name
    # the starved-film exponent is a shape of the relation, not a condition of the oil
    assert set(not_fitted) == {"speed_rpm", "load_nm", "oil_temp_c", "oil_thermal_expansion_per_k",
                               "quality_grade", "quality_grade_1", "quality_grade_2", "starvation_exponent"}


def test_filter_spec_partitions_exactly_the_set_leaves():
    spec = P.filter_spec(GB, OP, ["wear_ratio_1", "mesh_damping_ratio", "speed_rpm"])
    diff, _ = eqx.partition((GB, OP), spec)
    got = {jax.tree_util.keystr(k) for k, leaf in jax.tree_util.tree_flatten_with_path(diff)[0]}
    assert got == {"[0].stages[0].wear_depth", "[0].stages[0].damping_ratio", "[0].stages[1].damping_ratio",
                   "[1].speed"}


def test_cli_lists_the_registry(capsys):
    import json

    main(["parameters", "--json"])
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(P.REGISTRY)
    assert {r["name"] for r in rows if r["sweep"]} == set(TRACED)


def test_unknown_and_misused_names_say_what_is_allowed():
    with pytest.raises(ValueError, match="unknown parameter 'wear'; did you mean wear_ratio_1, wear_ratio_2, wear_ratio"):
        P.get("wear")
    with pytest.raises(GearboxFileError, match="bearing_stiffness_scale is not a key of the gearbox file"):
        set_values(BASE, {"bearing_stiffness_scale": 2.0})
    with pytest.raises(ValueError, match="teeth_pinion_1 is fixed when the gearbox is built"):
        P.get("teeth_pinion_1").apply(GB, OP, 20)
    np.testing.assert_allclose(P.get("bearing_stiffness_scale").apply(GB, OP, 2.0)[0].bearings[2].stiffness,
                               2 * np.asarray(GB.bearings[2].stiffness))


def test_plausible_ranges_lie_inside_the_bounds_and_hold_the_shipped_gearboxes():
    """A plausible range narrows the bounds and must accept every configured gearbox."""
    with_range = [p for p in P.REGISTRY.values() if p.plausible is not None]
    assert len(with_range) >= 10
    for p in with_range:
        lo, hi = p.plausible
        assert p.lo <= lo < hi <= p.hi, p.name
        if isinstance(p.default, (int, float)):
            assert p.implausible(p.default) is None, p.name
    for f in sorted((Path(__file__).resolve().parent.parent / "calibration" / "configs").glob("*.toml")):
        gj.load_gearbox(f)  # no implausible value


PHM_FILE = Path(__file__).resolve().parent.parent / "calibration" / "configs" / "phm09_helical.toml"


def test_ranges_size_the_contact_pairs_and_bound_the_fit():
    """A `[ranges]` entry on a macro-geometry value sizes the (static) contact pairs for
    every value in it and becomes the parameter's fit range; without one, a value beyond
    the built pairs is refused by name."""
    base = {k: v for k, v in read_gearbox_file(PHM_FILE).items() if k != "ranges"}
    gb0, op = gearbox_from_dict(base)
    gb, _ = gearbox_from_dict({**base, "ranges": {"helix_angle_deg": [10.0, 35.0], "face_width_mm_2": [10.0, 40.0]}})
    assert [s.n_pairs for s in gb0.stages] == [3, 3]
    for j, st in enumerate(gb.stages):  # enough pairs at the range's far corner, as the file derived them
        far = P.get(f"helix_angle_deg_{j + 1}").apply(gb, op, 35.0)[0]
        if j == 1:
            far = P.get("face_width_mm_2").apply(far, op, 40.0)[0]
        eps = float(far.stages[j].geometry().eps_g)
        assert st.n_pairs >= np.ceil(eps) and st.n_pairs > gb0.stages[j].n_pairs
    assert P.resolve("helix_angle_deg_1", gb).fit_range == (10.0, 35.0)  # the name for both stages bounds each
    assert P.resolve("face_width_mm_2", gb).fit_range == (10.0, 40.0)
    assert P.resolve("face_width_mm_1", gb).fit_range is None
    P.check_geometry_values(gb, "helix_angle_deg_1", [10.0, 35.0])
    with pytest.raises(ValueError, match=r"helix_angle_deg_1 = 35 deg: stage 1: n_pairs = 3 .*\[ranges\]"):
        P.check_geometry_values(gb0, "helix_angle_deg_1", [35.0])
    with pytest.raises(SweepError, match=r"helix_angle_deg_1 = 35 deg"):
        gj.sweep(gb0, op, grid={"helix_angle_deg_1": [20.0, 35.0]}, progress=False)
    # the value is traced: the overlap ratio's derivative in the helix angle against finite differences, jit = eager
    p = P.get("helix_angle_deg_1")

    def eps_b(v):
        return p.apply(gb, op, v)[0].stages[0].geometry().eps_b

    g = float(jax.grad(eps_b)(20.0))
    fd = (float(eps_b(20.0 + 1e-5)) - float(eps_b(20.0 - 1e-5))) / 2e-5
    assert g == pytest.approx(fd, rel=1e-6)
    assert float(jax.jit(eps_b)(23.0)) == pytest.approx(float(eps_b(23.0)), rel=1e-12)


@pytest.mark.parametrize("ranges, extra, match", [
    ({"helix_angel_deg": [1.0, 2.0]}, {}, "unknown parameter 'helix_angel_deg'.*helix_angle_deg"),
    ({"mesh_damping_ratio": [0.01, 0.1]}, {}, "mesh_damping_ratio: only parameters fitted within bounds take a range"),
    ({"helix_angle_deg_1": [30.0]}, {}, r"helix_angle_deg_1 = \[30.0\] is invalid: expected \[lo, hi\]"),
    ({"helix_angle_deg_1": [30.0, 20.0]}, {}, "expected"),
    ({"helix_angle_deg_1": [10.0, 50.0]}, {}, r"helix_angle_deg_1 = 50 deg is not allowed: it must lie in \[0, 45\]"),
    ({"helix_angle_deg_1": [0.0, 30.0]}, {}, "must lie above 0"),
    ({"helix_angle_deg_1": [22.0, 30.0]}, {}, r"does not hold the file's value helix_angle_deg_1 = 20 deg"),
    ({"helix_angle_deg_1": [10.0, 35.0]}, {"pairs_tracked": 3}, "pairs_tracked = 3 is fewer than the 4"),
    # the thesis gearbox's stage 2 (13 teeth) needs its profile shift at 13 deg, and at 5 deg interferes
    ({"helix_angle_deg_2": [5.0, 20.0]}, "thesis", r"the range of helix_angle_deg_2 holds an invalid geometry at "
     r"module 2 mm, helix 5 deg, face width 36 mm: stage 2: interference"),
])
def test_range_errors_name_the_key(ranges, extra, match):
    base = read_gearbox_file(None if extra == "thesis" else PHM_FILE)
    extra = {} if extra == "thesis" else extra
    d = {**base, "ranges": ranges, "stage": [{**base["stage"][0], **extra}, base["stage"][1]]}
    with pytest.raises(GearboxFileError, match=match):
        gearbox_from_dict(d)
