"""Independent NumPy/SciPy implementation of the gearjax model: the correctness oracle and
the speed baseline (what a user would write instead).

Written from the model's description (docs/model/), not from gearjax's code: it shares only the parameter
values (`params_from_gearbox` reads floats out of a `gearjax.Gearbox`). Differences by
design, so that agreement means something:

- absolute rotation angles (gearjax integrates angles relative to the nominal rotation);
- the working pressure angle by `scipy.optimize.brentq` (gearjax: Newton);
- the static equilibrium by a finite-difference Jacobian and `numpy.linalg.solve`
  (gearjax: `jax.jacfwd`);
- the Gauss rule along each contact segment can differ from gearjax's (`n_gauss`), so
  the quadrature error of gearjax's choice can be measured.

Integrators: `rk4(...)` (NumPy fixed step) and `solve(..., method=...)` (scipy
`solve_ivp`: RK45, DOP853, Radau, LSODA).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

XU_B = (-8.916465, 1.03303, 1.036077, -0.354068, 2.812084, -0.100601, 0.752755, -0.390958, 0.620305)
RHO_MIN, PH_MIN, VE_MIN = 0.5e-3, 1e6, 1e-3  # docs/model/friction.md guards (same values as gearjax)


@dataclass
class Stage:
    z_p: int
    z_g: int
    m_n: float
    alpha_n: float
    beta: float
    b: float
    x_p: float
    x_g: float
    h_a: float
    r_a_p: float | None
    r_a_g: float | None
    I_p: float
    I_g: float
    m_p: float
    m_g: float
    k_l: float
    xi: float
    wear: float
    phase: float
    E: float
    nu: float
    S: float
    hand: int
    n_pairs: int

    def geometry(self):
        """docs/model/geometry.md."""
        at = math.atan(math.tan(self.alpha_n) / math.cos(self.beta))
        rp = self.z_p * self.m_n / (2 * math.cos(self.beta))
        rg = self.z_g * self.m_n / (2 * math.cos(self.beta))
        rbp, rbg = rp * math.cos(at), rg * math.cos(at)
        bb = math.asin(math.sin(self.beta) * math.cos(self.alpha_n))
        inv = math.tan(at) - at + 2 * (self.x_p + self.x_g) * math.tan(self.alpha_n) / (self.z_p + self.z_g)
        awt = brentq(lambda a: math.tan(a) - a - inv, 1e-3, 1.4, xtol=1e-15)
        rap = rp + (self.h_a + self.x_p) * self.m_n if self.r_a_p is None else self.r_a_p
        rag = rg + (self.h_a + self.x_g) * self.m_n if self.r_a_g is None else self.r_a_g
        LAB = (rbp + rbg) * math.tan(awt)
        LCD = math.sqrt(rap**2 - rbp**2) + math.sqrt(rag**2 - rbg**2) - LAB
        LAC = LAB - math.sqrt(rag**2 - rbg**2)
        LCP = rbp * math.tan(awt) - LAC
        return dict(rbp=rbp, rbg=rbg, bb=bb, pbt=2 * math.pi * rbp / self.z_p, LAB=LAB, LAC=LAC, LCD=LCD, LCP=LCP,
                    B=self.b * math.tan(bb))


@dataclass
class Params:
    stages: tuple
    k_shaft: np.ndarray  # (3,)
    c_shaft: np.ndarray
    k_bear: np.ndarray  # (4, 3) x, y, z of p1, g1, p2, g2
    c_bear: np.ndarray
    J_m: float
    J_L: float
    wc: float
    zeta_c: float
    nu40: float
    nu100: float
    rho15: float
    expansion: float
    friction: str  # "none" | "constant" | "ehl"
    mu_const: float
    v_eps: float
    n_gauss: int
    sensor_w: np.ndarray  # (12,)
    sensor_gain: float
    speed: float
    T_L: float
    T_oil: float


def params_from_gearbox(gb, op) -> Params:
    """Parameter values only (floats and ints) from a gearjax `Gearbox` and `OperatingPoint`."""
    import gearjax as gj

    st = []
    for s in gb.stages:
        st.append(Stage(s.z_p, s.z_g, float(s.m_n), float(s.alpha_n), float(s.beta), float(s.b), float(s.x_p),
                        float(s.x_g), float(s.h_a), None if s.r_a_p is None else float(s.r_a_p),
                        None if s.r_a_g is None else float(s.r_a_g), float(s.inertia_p), float(s.inertia_g),
                        float(s.mass_p), float(s.mass_g), float(s.stiffness_density), float(s.damping_ratio),
                        float(s.wear_depth), float(s.mesh_phase), float(s.young_modulus), float(s.poisson_ratio),
                        float(s.roughness), int(s.hand), int(s.n_pairs)))
    fr = gb.friction
    name = "none" if isinstance(fr, gj.NoFriction) else "constant" if isinstance(fr, gj.ConstantFriction) else "ehl"
    return Params(tuple(st), np.array([float(s.stiffness) for s in gb.shafts]),
                  np.array([float(s.damping) for s in gb.shafts]),
                  np.array([np.asarray(b.stiffness) for b in gb.bearings]),
                  np.array([np.asarray(b.damping) for b in gb.bearings]),
                  float(gb.motor.inertia), float(gb.load_inertia), float(gb.motor.bandwidth), float(gb.motor.zeta),
                  float(gb.oil.nu40), float(gb.oil.nu100), float(gb.oil.density15), float(gb.oil.expansion), name,
                  float(getattr(fr, "mu", 0.0)), float(fr.v_eps), int(fr.n_gauss), np.asarray(gb.sensor.weights, dtype=float),
                  float(gb.sensor.gain), float(op.speed), float(op.load_torque), float(op.oil_temperature))


class Reference:
    """The 18-DOF model in NumPy. State: absolute angles and translations (18), their
    rates (18), the integral of the motor speed error (1)."""

    def __init__(self, p: Params, n_gauss: int | None = None, mean_stiffness: bool = False):
        self.p = p
        self.mean_stiffness = mean_stiffness
        self.g = [s.geometry() for s in p.stages]
        self.gx, self.gw = np.polynomial.legendre.leggauss(p.n_gauss if n_gauss is None else n_gauss)
        self.gw = self.gw / 2.0
        s1, s2 = p.stages
        r2 = s1.z_p / s1.z_g
        r3 = r2 * s2.z_p / s2.z_g
        self.ratio = np.array([1.0, 1.0, r2, r2, r3, r3])
        self.I = np.array([p.J_m, s1.I_p, s1.I_g, s2.I_p, s2.I_g, p.J_L])
        self.mass = np.concatenate([self.I, np.repeat([s1.m_p, s1.m_g, s2.m_p, s2.m_g], 3)])
        J_eq = float(np.sum(self.I * self.ratio**2))
        self.Kp, self.Ki = 2 * p.zeta_c * p.wc * J_eq, p.wc**2 * J_eq
        self.T_ff = p.T_L * r3
        self.omega = p.speed * self.ratio
        # oil (Walther through the catalogue points; density linear in T)
        w = lambda nu: math.log10(math.log10(nu * 1e6 + 0.7))  # noqa: E731
        Bw = (w(p.nu40) - w(p.nu100)) / (math.log10(373.15) - math.log10(313.15))
        Aw = w(p.nu40) + Bw * math.log10(313.15)
        nu = (10 ** (10 ** (Aw - Bw * math.log10(p.T_oil))) - 0.7) * 1e-6
        self.eta0 = nu * p.rho15 * (1 - p.expansion * (p.T_oil - 288.15))
        self.L_mean, self.C_mesh, self.E_eff = [], [], []
        for s, g in zip(p.stages, self.g):
            Lm = (g["LCD"] - s.wear) / g["pbt"] * s.b / math.cos(g["bb"])
            me = 1.0 / (g["rbp"] ** 2 / s.I_p + g["rbg"] ** 2 / s.I_g)
            self.L_mean.append(Lm)
            self.C_mesh.append(2 * s.xi * math.sqrt(s.k_l * Lm * me))
            self.E_eff.append(2.0 / (2 * (1 - s.nu**2) / s.E))

    # -- mesh ---------------------------------------------------------------------------
    def _segments(self, j, DL, a1, a2):
        g = self.g[j]
        lo = np.maximum(DL - g["B"], a1)
        hi = np.minimum(DL, a2)
        span = np.maximum(hi - lo, 0.0)
        u = 0.5 * (lo + hi)[:, None] + 0.5 * span[:, None] * self.gx[None, :]
        return span / math.sin(g["bb"]), u

    def _mu(self, j, u, w, wp, wg):
        p, g = self.p, self.g[j]
        rho_p = g["LAC"] + u
        rho_g = g["LAB"] - g["LAC"] - u
        u1, u2 = wp * rho_p, wg * rho_g
        vs, ve = u1 - u2, 0.5 * (u1 + u2)
        sign = np.tanh(vs / p.v_eps)
        if p.friction == "constant":
            return p.mu_const * sign, rho_p, rho_g, vs
        sr = np.abs(vs / np.maximum(ve, VE_MIN))
        rp, rg = np.maximum(rho_p, RHO_MIN), np.maximum(rho_g, RHO_MIN)
        R = rp * rg / ((rp + rg) * math.cos(g["bb"]))
        ph = np.sqrt(max(w, 0.0) * self.E_eff[j] / (2 * math.pi * R) + PH_MIN**2) * 1e-9  # GPa
        nu0 = self.eta0 * 1e3  # mPa s
        b = XU_B
        x = sr * ph * math.log10(nu0)
        f = b[0] + b[3] * x + b[4] * np.exp(-x) + b[8] * math.exp(p.stages[j].S * 1e6)
        with np.errstate(divide="ignore"):
            mu = np.exp(f) * ph ** b[1] * sr ** b[2] * np.maximum(ve, VE_MIN) ** b[5] * nu0 ** b[6] * R ** b[7]
        return mu * sign, rho_p, rho_g, vs

    def mesh(self, j, t, th, thd):
        """(F, F_f, T_fp, T_fg) of stage j; th, thd absolute angles/translations and rates."""
        s, g = self.p.stages[j], self.g[j]
        ip, ig = (1, 2) if j == 0 else (3, 4)
        yp, yg = 6 + 6 * j + 1, 6 + 6 * j + 4
        zp, zg = yp + 1, yg + 1
        tb = s.hand * math.tan(g["bb"])
        lam = g["rbp"] * th[ip] - g["rbg"] * th[ig] + th[yp] - th[yg] + tb * (th[zp] - th[zg])
        lamd = g["rbp"] * thd[ip] - g["rbg"] * thd[ig] + thd[yp] - thd[yg] + tb * (thd[zp] - thd[zg])
        DL = np.mod(g["rbp"] * th[ip] + np.arange(s.n_pairs) * g["pbt"] + s.phase, s.n_pairs * g["pbt"])
        length, _ = self._segments(j, DL, s.wear, g["LCD"])
        Lsum = float(length.sum())
        K = s.k_l * (self.L_mean[j] if self.mean_stiffness else Lsum)
        F = K * lam + self.C_mesh[j] * lamd
        if self.p.friction == "none":
            return F, 0.0, 0.0, 0.0
        w = max(F / math.cos(g["bb"]), 0.0) / max(Lsum, 1e-9)
        Ff = Tp = Tg = 0.0
        split = max(g["LCP"], s.wear)
        for a1, a2 in ((s.wear, split), (split, g["LCD"])):
            ln, u = self._segments(j, DL, a1, a2)
            mu, rp, rg, _ = self._mu(j, u, w, thd[ip], thd[ig])
            q = w * ln[:, None] * self.gw[None, :] * mu
            Ff += q.sum()
            Tp += (q * rp).sum()
            Tg += (q * rg).sum()
        return F, Ff, Tp, Tg

    # -- equations of motion (docs/model/dynamics.md) ---------------------------------------------
    def rhs(self, t, y):
        th, thd, eint = y[:18], y[18:36], y[36]
        p = self.p
        f = np.zeros(18)
        for k, (a, b) in enumerate(((0, 1), (2, 3), (4, 5))):
            tq = p.k_shaft[k] * (th[a] - th[b]) + p.c_shaft[k] * (thd[a] - thd[b])
            f[a] -= tq
            f[b] += tq
        for j in range(2):
            F, Ff, Tp, Tg = self.mesh(j, t, th, thd)
            s, g = p.stages[j], self.g[j]
            ip, ig = (1, 2) if j == 0 else (3, 4)
            base_p, base_g = 6 + 6 * j, 6 + 6 * j + 3
            f[ip] -= g["rbp"] * F + Tp
            f[ig] += g["rbg"] * F + Tg
            f[base_p + 1] -= F
            f[base_g + 1] += F
            ax = s.hand * math.tan(g["bb"]) * F
            f[base_p + 2] -= ax
            f[base_g + 2] += ax
            f[base_p] += Ff
            f[base_g] -= Ff
        xs = th[6:].reshape(4, 3)
        vs = thd[6:].reshape(4, 3)
        f[6:] -= (p.k_bear * xs + p.c_bear * vs).reshape(-1)
        e = self.omega[0] - thd[0]
        f[0] += self.T_ff + self.Kp * e + self.Ki * eint
        f[5] -= p.T_L
        return np.concatenate([thd, f / self.mass, [e]])

    def equilibrium(self):
        """Static deflection under the mean torques, mean stiffness, no friction; motor
        angle 0. Finite-difference Jacobian (the forces are linear there)."""
        lin = Reference(Params(**{**self.p.__dict__, "friction": "none"}), mean_stiffness=True)

        def force(q):
            y = np.concatenate([q, self.omega.tolist() + [0.0] * 12, [0.0]])
            return lin.rhs(0.0, y)[18:36] * self.mass

        f0 = force(np.zeros(18))
        J = np.empty((18, 18))
        h = 1e-7
        for k in range(18):
            e = np.zeros(18)
            e[k] = h
            J[:, k] = (force(e) - force(-e)) / (2 * h)
        q = np.zeros(18)
        q[1:] = np.linalg.solve(-J[1:, 1:], f0[1:])
        return q

    def y0(self):
        return np.concatenate([self.equilibrium(), np.concatenate([self.omega, np.zeros(12)]), [0.0]])

    def relative(self, t, Y):
        """Rotations relative to the nominal rotation, as gearjax reports `q`: (N, 18)."""
        q = Y[:, :18].copy()
        q[:, :6] -= self.omega[None, :] * np.asarray(t)[:, None]
        return q

    def sensor(self, t, Y):
        acc = np.array([self.rhs(ti, yi)[24:36] for ti, yi in zip(t, Y)])
        return self.p.sensor_gain * acc @ self.p.sensor_w


def rk4(ref: Reference, t1: float, dt: float, save_every: int = 1):
    """NumPy fixed-step RK4 from t = 0: **returns** `(t, Y)` at every `save_every` steps."""
    n = int(round(t1 / dt))
    y = ref.y0()
    ts, ys = [0.0], [y]
    f = ref.rhs
    for i in range(n):
        t = i * dt
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (i + 1) % save_every == 0:
            ts.append((i + 1) * dt)
            ys.append(y)
    return np.array(ts), np.array(ys)


def solve(ref: Reference, t_eval, method: str = "DOP853", rtol: float = 1e-8, atol: float = 1e-12, **kw):
    """scipy `solve_ivp` from t = 0 to `t_eval[-1]`. **Returns:** `(t, Y, nfev)`."""
    sol = solve_ivp(ref.rhs, (0.0, float(t_eval[-1])), ref.y0(), method=method, t_eval=t_eval, rtol=rtol, atol=atol,
                    **kw)
    if not sol.success:
        raise RuntimeError(f"solve_ivp({method}) failed: {sol.message}")
    return sol.t, sol.y.T, sol.nfev
