"""Fit the thesis gearbox's unpublished low-frequency values to the two modal facts the
thesis reports of its own linear model (5.9, Fig 5-14): the first mode at 84.6 Hz, and
modes 8-10 near the second harmonic of the stage-1 mesh, 2 f_m1 = 2871 Hz.

The values the thesis does not give (its gearbox file marks them ASSUMED): the load
inertia, the three torsional stiffnesses (the two rubber couplings and the intermediate
shaft) and the stiffness of each of the four bearings (the same in x, y, z). They are
fitted in log coordinates by bounded least squares with the derivatives of the natural
frequencies (`gj.natural_frequencies`, `jax.jacfwd` through the eigenvalues), inside
physical ranges, with a weak prior (a factor 10 per standard deviation) towards first
guesses (`ASSUMED`) so that the smallest change that meets the facts is found, and with modes 7
and 11 kept at least 15 % away from 2871 Hz (so that exactly the thesis's three modes are
near it).

Mode numbering is the thesis's: mode 1 is the lowest flexible mode; the motor's speed
controller (a 2 Hz pole of gearjax's drive, absent from the thesis's model) is not counted.

    python calibration/thesis_modes.py [--out calibration/results]

Writes `thesis_modes.{md,json}`. The embedded gearbox file holds the fitted values rounded to
three digits (the page's last column gives its modes); the fit starts from, and its prior is
centred on, first guesses (`ASSUMED`), not on the file's values.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import gearjax as gj

F1, F2M = 84.6, 2871.0  # Hz: the thesis's first mode and 2 f_m1 (2 x 24.75 Hz x 58 teeth)
MODES_NEAR = (8, 9, 10)  # the thesis's mode numbers near 2 f_m1
TOL_F1, TOL_F2M = 0.02, 0.10  # the acceptance: 84.6 Hz +- 2 %, three modes within +- 10 % of 2871 Hz
SIGMA_F1, SIGMA_F2M = 0.002, 0.02  # relative weights of the residuals (well inside the tolerances)
GAP = math.log(1.15)  # modes 7 and 11 at least 15 % from 2871 Hz
PRIOR_DECADES = 1.0  # prior standard deviation of each log value, in decades

# name, physical range (SI), reader of the present value
PARAMS = (
    ("load_inertia_kgm2", (0.02, 5.0)),
    ("k1_coupling_nm_per_rad", (1e3, 2e5)),
    ("k2_shaft_nm_per_rad", (2e4, 1e5)),
    ("k3_coupling_nm_per_rad", (1e3, 2e5)),
    ("bearing_p1_n_per_m", (5e7, 2e9)),
    ("bearing_g1_n_per_m", (5e7, 2e9)),
    ("bearing_p2_n_per_m", (5e7, 2e9)),
    ("bearing_g2_n_per_m", (5e7, 2e9)),
)


# first guesses (the fit's start and the prior's centre): a 15 kW generator rotor through
# the rig's 3.678 speed-up gearbox, rubber jaw couplings, G J / L of a 60 mm intermediate
# shaft, 1e8 N/m rolling bearings
ASSUMED = np.array([2.0, 1.0e4, 4.3e4, 1.0e4, 1e8, 1e8, 1e8, 1e8])


def present(gb):
    """The eight values of `gb` (SI; a bearing's mean over x, y, z)."""
    return np.array([float(gb.load_inertia)] + [float(s.stiffness) for s in gb.shafts]
                    + [float(np.mean(b.stiffness)) for b in gb.bearings])


def with_values(gb, x):
    """The gearbox with the eight values `x` (SI) set; bearing stiffness equal in x, y, z."""
    gb = eqx.tree_at(lambda g: g.load_inertia, gb, x[0])
    gb = eqx.tree_at(lambda g: tuple(s.stiffness for s in g.shafts), gb, tuple(x[1 + i] for i in range(3)))
    return eqx.tree_at(lambda g: tuple(b.stiffness for b in g.bearings), gb,
                       tuple(jnp.full(3, 1.0) * x[4 + i] for i in range(4)))


def flexible(f):
    """The flexible modes (Hz) in the thesis's numbering: without the controller's pole."""
    return f[1:]


def residuals(gb, op, logx, logx0):
    f = flexible(gj.natural_frequencies(with_values(gb, jnp.exp(logx)), op))
    r_f1 = jnp.log(f[0] / F1) / SIGMA_F1
    r_f2 = jnp.stack([jnp.log(f[m - 1] / F2M) for m in MODES_NEAR]) / SIGMA_F2M
    # the neighbours (modes 7 and 11) stay out of the band: without this the sorted
    # frequencies let the fit pile every bearing mode onto 2871 Hz (7 modes at once)
    gap = jnp.stack([jnp.abs(jnp.log(f[m - 1] / F2M)) for m in (MODES_NEAR[0] - 1, MODES_NEAR[-1] + 1)])
    r_gap = jnp.maximum(0.0, GAP - gap) / SIGMA_F2M
    r_prior = (logx - logx0) / (PRIOR_DECADES * math.log(10.0))
    return jnp.concatenate([r_f1[None], r_f2, r_gap, r_prior])


def fit(gb, op):
    """Bounded least squares (`scipy.optimize.least_squares`, trust-region reflective) in
    log coordinates with the Jacobian from `jax.jacfwd`. **Returns** `(x, result)`."""
    from scipy.optimize import least_squares

    logx0 = jnp.log(jnp.asarray(ASSUMED))
    lo = np.log([r[0] for _, r in PARAMS])
    hi = np.log([r[1] for _, r in PARAMS])
    fun = jax.jit(lambda z: residuals(gb, op, z, logx0))
    jac = jax.jit(jax.jacfwd(lambda z: residuals(gb, op, z, logx0)))
    z0 = np.clip(np.asarray(logx0), lo + 1e-9, hi - 1e-9)
    res = least_squares(lambda z: np.asarray(fun(jnp.asarray(z))), z0, jac=lambda z: np.asarray(jac(jnp.asarray(z))),
                        bounds=(lo, hi), method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=500)
    return np.exp(res.x), res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(pathlib.Path(__file__).parent / "results"))
    args = ap.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    gb, op = gj.load_gearbox()
    gb_file = gb  # the embedded file holds the fit's values, rounded
    x_file = present(gb_file)
    x0 = ASSUMED
    t0 = time.perf_counter()
    x, sol = fit(gb, op)
    wall = time.perf_counter() - t0
    f_before = flexible(np.asarray(gj.natural_frequencies(with_values(gb, jnp.asarray(x0)), op)))
    f_file = flexible(np.asarray(gj.natural_frequencies(gb_file, op)))
    fitted = with_values(gb, jnp.asarray(x))
    f_after = flexible(np.asarray(gj.natural_frequencies(fitted, op)))
    m = gj.modes(gj.linearize(fitted, op))
    near = [f_after[k - 1] for k in MODES_NEAR]
    ok_f1 = abs(f_after[0] / F1 - 1) <= TOL_F1
    ok_f2 = all(abs(f / F2M - 1) <= TOL_F2M for f in near)
    at_bound = [n for (n, (lo, hi)), v in zip(PARAMS, x) if v <= lo * 1.001 or v >= hi * 0.999]
    res = dict(values=dict(zip([n for n, _ in PARAMS], x.tolist())), first_guess=dict(zip([n for n, _ in PARAMS],
               x0.tolist())), ranges={n: list(r) for n, r in PARAMS}, modes_before_hz=f_before.tolist(),
               modes_after_hz=f_after.tolist(), file_values=dict(zip([n for n, _ in PARAMS], x_file.tolist())),
               modes_file_hz=f_file.tolist(), first_mode_ok=bool(ok_f1), modes_near_2fm1_ok=bool(ok_f2),
               at_bound=at_bound, evaluations=int(sol.nfev), cost=float(2 * sol.cost), wall_s=wall)
    (out / "thesis_modes.json").write_text(json.dumps(res, indent=1))
    lines = ["# The thesis preset's modes", "",
             "Written by `calibration/thesis_modes.py`: the unpublished low-frequency values of the thesis "
             "gearbox fitted to the two modal facts of thesis 5.9 (first mode 84.6 Hz; modes 8-10 near "
             f"2 f_m1 = 2871 Hz), {sol.nfev} evaluations, {wall:.0f} s on this machine "
             "(most of it compiling the eigenvalues' Jacobian).", "",
             "| value | range | first guess | fitted | embedded file |", "|---|---|---|---|---|"]
    for (n, (lo, hi)), a, b, c in zip(PARAMS, x0, x, x_file):
        lines.append(f"| {n} | {lo:.3g} - {hi:.3g} | {a:.4g} | {b:.4g} | {c:.4g} |")
    lines += ["", f"At a bound: {', '.join(at_bound) if at_bound else 'none'}.", "",
              "| mode | first guess (Hz) | fitted (Hz) | embedded file (Hz) | fitted: dominant DOFs (kinetic "
              "energy) |", "|---|---|---|---|---|"]
    for k in range(len(f_after)):
        dom = ", ".join(f"{nm} {e:.2f}" for nm, e in m.dominant(k + 1))
        lines.append(f"| {k + 1} | {f_before[k]:.1f} | {f_after[k]:.1f} | {f_file[k]:.1f} | {dom} |")
    lines += ["", f"- First mode {f_after[0]:.2f} Hz: {100 * (f_after[0] / F1 - 1):+.2f} % of 84.6 Hz "
              f"({'within' if ok_f1 else 'outside'} +-2 %).",
              f"- Modes {MODES_NEAR[0]}-{MODES_NEAR[-1]}: " + ", ".join(f"{f:.0f}" for f in near)
              + " Hz: " + ", ".join(f"{100 * (f / F2M - 1):+.1f} %" for f in near)
              + f" of 2871 Hz ({'all within' if ok_f2 else 'not all within'} +-10 %)."]
    (out / "thesis_modes.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
