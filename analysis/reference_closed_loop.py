#!/usr/bin/python3
"""Independent numpy reference of the atc closed loop (Yih & Wu 2020) and of three
comparison laws.

Written only from the model's equations with their signs restored (docs/model.md)
and, for the comparison laws, from their stated forms (docs/controllers.md); it does not
share code or derivations with the C++ sources.  Equation numbers (1)-(28) are the
paper's, as used in docs/model.md and docs/controllers.md.

State of yih_wu_2020 (15 numbers):
    z = [q (2), q' (2), x_hat (2), theta_d_hat (5), theta_k_hat (4)]
Comparison laws (controller.type; see LAWS):
    slotine_li_known_kinematics (1b)   z = [q, q', theta_d_hat]                 (9)
    cheah_liu_slotine_2006 (1a)        z = [q, q', theta_d_hat, theta_k_hat]    (13)
    transpose_jacobian_adaptive (1c)   z = [q, q', theta_k_hat, theta_g_hat]    (10)

Usage:
    reference_closed_loop.py selfcheck
    reference_closed_loop.py simulate --mode tracking|setpoint --t-final T \
        --rtol R --method BDF|Radau|LSODA|DOP853 [--atol A] [--out FILE.npz]
    reference_closed_loop.py selfcheck TYPE   # V' identity of a comparison law, with sign flips
    reference_closed_loop.py compare FILE.h5 [--rtol 1e-10] [--method auto|Radau|BDF|DOP853]
        (atc.run/2 or /1 files of the types in LAWS; exit 2 for another controller, or for
        transpose_jacobian_adaptive on a tracking run)
    reference_closed_loop.py timing   # LSODA/BDF/Radau/DOP853 at rtol 1e-6, 1e-8
"""
from __future__ import annotations

import argparse
import configparser
import dataclasses
import sys
import time
from dataclasses import dataclass, field

import numpy as np

# State layout -------------------------------------------------------------
IQ = slice(0, 2)
IQD = slice(2, 4)
IXH = slice(4, 6)
ITD = slice(6, 11)
ITK = slice(11, 15)
BLOCKS = {"q": IQ, "qdot": IQD, "x_hat": IXH, "theta_d_hat": ITD,
          "theta_k_hat": ITK}
NSTATE = 15


@dataclass
class Params:
    """Physical, camera, controller and initial-condition parameters.

    Defaults: Section 5.1 (plant, camera) and Section 5.2 (experiments) of
    the paper (docs/model.md).
    """
    # robot (Section 5.1)
    m1: float = 1.0
    m2: float = 2.0
    l1: float = 1.0
    l2: float = 1.2
    lc1: float = 0.5
    lc2: float = 0.6
    I1: float = 0.12
    I2: float = 0.25
    g: float = 9.81
    # camera
    v1: float = 400.0
    v2: float = 500.0
    x0: np.ndarray = field(default_factory=lambda: np.array([100.0, 200.0]))
    # controller (Section 5.2)
    kp: float = 1.0
    kv: float = 0.1
    alpha: float = 10.0
    lam: float = 4.0
    gamma_d: np.ndarray = field(default_factory=lambda: 0.5 * np.ones(5))   # diag of Gamma_d
    gamma_k: np.ndarray = field(default_factory=lambda: 100.0 * np.ones(4))  # diag of Gamma_k
    # comparison laws (docs/controllers.md); unused by yih_wu_2020
    k_s: float = 0.0      # 1a: -k_s s in tau (controller.k_s, default 0)
    kd: float = 1.0       # 1c: joint damping, N m s/rad (controller.kd)
    # initial conditions (Section 5.2)
    q0: np.ndarray = field(default_factory=lambda: np.array([np.pi / 4, -np.pi / 4]))
    qd0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    x_tilde0: np.ndarray = field(default_factory=lambda: np.zeros(2))  # x(0) - x_hat(0)
    theta_d_hat0: np.ndarray = field(default_factory=lambda: np.array([1.67, 0.485, 0.6, 0.125, 0.6]))
    theta_k_hat0: np.ndarray = field(default_factory=lambda: np.array([200.0, 400.0, 250.0, 300.0]))
    # desired trajectory
    mode: str = "tracking"    # "tracking" (circle) or "setpoint"
    center: np.ndarray = field(default_factory=lambda: np.array([420.0, 200.0]))
    radius: np.ndarray = field(default_factory=lambda: np.array([120.0, 150.0]))
    omega: float = 4.0
    point: np.ndarray = field(default_factory=lambda: np.array([540.0, 200.0]))

    # ---- true parameter vectors -------------------------------------------
    @property
    def theta_d(self) -> np.ndarray:
        """theta_d = [t1..t5] of Section 5.1 (plant (1))."""
        return np.array([
            self.I1 + self.I2 + self.m1 * self.lc1 ** 2
            + self.m2 * (self.l1 ** 2 + self.lc2 ** 2),
            self.I2 + self.m2 * self.lc2 ** 2,
            self.m2 * self.l1 * self.lc2,
            self.m1 * self.lc1 + self.m2 * self.l1,
            self.m2 * self.lc2,
        ])

    @property
    def theta_k(self) -> np.ndarray:
        """theta_k = [v1 l1, v1 l2, v2 l1, v2 l2] (camera section)."""
        return np.array([self.v1 * self.l1, self.v1 * self.l2,
                         self.v2 * self.l1, self.v2 * self.l2])


# ---------------------------------------------------------------------------
# Plant (1), Section 5.1
# ---------------------------------------------------------------------------
def inertia(q, td):
    """M(q) of (1): [[t1 + 2 t3 c2, t2 + t3 c2], [t2 + t3 c2, t2]]."""
    c2 = np.cos(q[1])
    return np.array([[td[0] + 2 * td[2] * c2, td[1] + td[2] * c2],
                     [td[1] + td[2] * c2, td[1]]])


def coriolis(q, qd, td):
    """C(q, q') of (1), Christoffel form (M' - 2C skew)."""
    s2 = np.sin(q[1])
    t3 = td[2]
    return np.array([[-t3 * s2 * qd[1], -t3 * s2 * (qd[0] + qd[1])],
                     [t3 * s2 * qd[0], 0.0]])


def gravity(q, td, g):
    """G(q) of (1): [t4 g c1 + t5 g c12, t5 g c12]."""
    c1 = np.cos(q[0])
    c12 = np.cos(q[0] + q[1])
    return np.array([td[3] * g * c1 + td[4] * g * c12, td[4] * g * c12])


def Y_r(q, qd, qrd, qrdd, g):
    """Dynamic regressor (Property 3): Y_r theta_d = M q_r'' + C(q,q') q_r' + G."""
    c1, c2 = np.cos(q[0]), np.cos(q[1])
    s2 = np.sin(q[1])
    c12 = np.cos(q[0] + q[1])
    r1 = [qrdd[0], qrdd[1],
          (2 * qrdd[0] + qrdd[1]) * c2 - (qd[1] * qrd[0] + (qd[0] + qd[1]) * qrd[1]) * s2,
          g * c1, g * c12]
    r2 = [0.0, qrdd[0] + qrdd[1], s2 * qd[0] * qrd[0] + c2 * qrdd[0], 0.0, g * c12]
    return np.array([r1, r2])


# ---------------------------------------------------------------------------
# Camera
# ---------------------------------------------------------------------------
def camera(q, P: Params):
    """x = diag(v1, v2) p(q) + x0, p = [l1 c1 + l2 c12, l1 s1 + l2 s12]."""
    q1, q12 = q[0], q[0] + q[1]
    p = np.array([P.l1 * np.cos(q1) + P.l2 * np.cos(q12),
                  P.l1 * np.sin(q1) + P.l2 * np.sin(q12)])
    return np.array([P.v1, P.v2]) * p + P.x0


def jac(q, tk):
    """J(q, theta_k) = [[-k1 s1 - k2 s12, -k2 s12], [k3 c1 + k4 c12, k4 c12]]  (x' = J q')."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-tk[0] * s1 - tk[1] * s12, -tk[1] * s12],
                     [tk[2] * c1 + tk[3] * c12, tk[3] * c12]])


def jac_dq(q, tk):
    """(dJ/dq1, dJ/dq2) of J(q, theta_k), used in J^' of (8)."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    d2 = np.array([[-tk[1] * c12, -tk[1] * c12],
                   [-tk[3] * s12, -tk[3] * s12]])
    d1 = np.array([[-tk[0] * c1, 0.0],
                   [-tk[2] * s1, 0.0]]) + d2
    return d1, d2


def Y_k(q, qd):
    """Kinematic regressor: J(q, theta_k) q' = Y_k(q, q') theta_k."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    w = qd[0] + qd[1]
    return np.array([[-s1 * qd[0], -s12 * w, 0.0, 0.0],
                     [0.0, 0.0, c1 * qd[0], c12 * w]])


# ---------------------------------------------------------------------------
# Desired trajectory (Section 5.2)
# ---------------------------------------------------------------------------
def desired(t, P: Params):
    """x_d, x_d', x_d'': circle [420 + 120 cos 4t, 200 + 150 sin 4t] or set-point [540, 200]."""
    if P.mode == "tracking":
        w = P.omega
        c, s = np.cos(w * t), np.sin(w * t)
        xd = P.center + P.radius * np.array([c, s])
        xdd = P.radius * w * np.array([-s, c])
        xddd = P.radius * w * w * np.array([-c, -s])
        return xd, xdd, xddd
    if P.mode == "setpoint":
        return P.point.copy(), np.zeros(2), np.zeros(2)
    raise ValueError(P.mode)


# ---------------------------------------------------------------------------
# Controller (4)-(14) and closed loop
# ---------------------------------------------------------------------------
def controller(t, z, P: Params):
    """Evaluate all controller signals at (t, z).  Returns a dict with

    x (camera), x_tilde (4), e_x (5), x_hat_dot (14), e_v (6), J_hat, q_r' (7),
    theta_k_hat' (13), J_hat' (as in (8)), q_r'' (8), s (9), Y_r, tau (11),
    theta_d_hat' (12).
    """
    q, qd, xh = z[IQ], z[IQD], z[IXH]
    tdh, tkh = z[ITD], z[ITK]
    xd, xdd, xddd = desired(t, P)
    x = camera(q, P)
    xt = x - xh                                   # (4)
    ex = xh - xd                                  # (5)
    Jh = jac(q, tkh)
    xhd = Jh @ qd + P.lam * xt                    # (14)
    ev = xhd - xdd                                # (6)
    tkhd = P.gamma_k * (Y_k(q, qd).T @ xt)        # (13)
    d1, d2 = jac_dq(q, tkh)
    Jhd = d1 * qd[0] + d2 * qd[1] + jac(q, tkhd)  # J^' in (8)
    u = xdd - P.alpha * ex
    qrd = np.linalg.solve(Jh, u)                  # (7)
    # (8): J^-1 (x_d'' - alpha e_v) + (-J^-1 J^' J^-1)(x_d' - alpha e_x)
    qrdd = np.linalg.solve(Jh, xddd - P.alpha * ev - Jhd @ qrd)
    s = qd - qrd                                  # (9)
    Yr = Y_r(q, qd, qrd, qrdd, P.g)
    tau = -Jh.T @ (P.kv * ev + P.kp * ex) + Yr @ tdh   # (11)
    tdhd = -P.gamma_d * (Yr.T @ s)                # (12)
    return dict(x=x, x_tilde=xt, e_x=ex, x_hat_dot=xhd, e_v=ev, J_hat=Jh,
                qr_dot=qrd, theta_k_hat_dot=tkhd, J_hat_dot=Jhd, qr_ddot=qrdd,
                s=s, Y_r=Yr, tau=tau, theta_d_hat_dot=tdhd, x_d=xd, x_d_dot=xdd,
                det_J_hat=np.linalg.det(Jh))


def plant_accel(q, qd, tau, P: Params):
    """q'' = M^-1 (tau - C q' - G) with the TRUE theta_d, plant (1)."""
    td = P.theta_d
    return np.linalg.solve(inertia(q, td),
                           tau - coriolis(q, qd, td) @ qd - gravity(q, td, P.g))


def rhs(t, z, P: Params):
    """Closed-loop vector field z' = f(t, z): plant (1) under (11), with (12), (13), (14)."""
    c = controller(t, z, P)
    dz = np.empty(NSTATE)
    dz[IQ] = z[IQD]
    dz[IQD] = plant_accel(z[IQ], z[IQD], c["tau"], P)
    dz[IXH] = c["x_hat_dot"]
    dz[ITD] = c["theta_d_hat_dot"]
    dz[ITK] = c["theta_k_hat_dot"]
    return dz


def initial_state(P: Params):
    """z(0) of Section 5.2; x_hat(0) = x(0) - x_tilde(0) (= x(0) by default)."""
    z = np.empty(NSTATE)
    z[IQ] = P.q0
    z[IQD] = P.qd0
    z[IXH] = camera(P.q0, P) - P.x_tilde0
    z[ITD] = P.theta_d_hat0
    z[ITK] = P.theta_k_hat0
    return z


# ---------------------------------------------------------------------------
# Lyapunov function (18) and its derivative (24)-(25)
# ---------------------------------------------------------------------------
def lyapunov(t, z, P: Params):
    """V of (18), using the true theta_d, theta_k (analyst's tool)."""
    c = controller(t, z, P)
    s, ex, xt = c["s"], c["e_x"], c["x_tilde"]
    M = inertia(z[IQ], P.theta_d)
    tdt = z[ITD] - P.theta_d
    tkt = z[ITK] - P.theta_k
    return (0.5 * s @ M @ s + 0.5 * (P.kp + P.alpha * P.kv) * ex @ ex
            + 0.5 * np.sum(tdt ** 2 / P.gamma_d) + 0.5 * np.sum(tkt ** 2 / P.gamma_k)
            + 0.5 * xt @ xt)


def A_matrix(P: Params):
    """A of (25) (6x6: the 3x3 pattern times I2)."""
    a, kp, kv, l = P.alpha, P.kp, P.kv, P.lam
    A3 = np.array([[a * kp, 0.0, -l * kp / 2],
                   [0.0, kv, -l * kv / 2],
                   [-l * kp / 2, -l * kv / 2, l]])
    return np.kron(A3, np.eye(2))


def lyapunov_dot(t, z, P: Params):
    """-y^T A y of (24), y = [e_x; e_v; x_tilde]."""
    c = controller(t, z, P)
    y = np.concatenate([c["e_x"], c["e_v"], c["x_tilde"]])
    return -y @ A_matrix(P) @ y


# ---------------------------------------------------------------------------
# Self-checks
# ---------------------------------------------------------------------------
def random_state(rng, P: Params, t_range=(0.0, 10.0)):
    """A random state near the operating region, with det J^ bounded away from 0."""
    while True:
        z = np.empty(NSTATE)
        z[IQ] = rng.uniform(-np.pi, np.pi, 2)
        z[IQD] = rng.normal(0, 2, 2)
        z[IXH] = camera(z[IQ], P) + rng.normal(0, 20, 2)
        z[ITD] = P.theta_d * rng.uniform(0.2, 1.8, 5)
        z[ITK] = P.theta_k * rng.uniform(0.5, 1.5, 4)
        t = rng.uniform(*t_range)
        Jh = jac(z[IQ], z[ITK])
        if abs(np.linalg.det(Jh)) > 0.2 * P.v1 * P.v2 * P.l1 * P.l2:
            return t, z


def selfcheck(n=200, seed=1, verbose=True):
    """Run the checks of the brief; returns dict of max residuals."""
    P = Params()
    rng = np.random.default_rng(seed)
    res = dict(regressor=0.0, Yk=0.0, J_fd=0.0, lyap=0.0, lyap_tracking=0.0,
               lyap_setpoint=0.0, skew=0.0, x0=0.0)
    td, tk = P.theta_d, P.theta_k
    for _ in range(n):
        q = rng.uniform(-np.pi, np.pi, 2)
        qd, qrd, qrdd = rng.normal(0, 3, (3, 2))
        lhs = Y_r(q, qd, qrd, qrdd, P.g) @ td
        r = inertia(q, td) @ qrdd + coriolis(q, qd, td) @ qrd + gravity(q, td, P.g)
        res["regressor"] = max(res["regressor"], np.max(np.abs(lhs - r)) / np.max(np.abs(r)))
        tkr = tk * rng.uniform(0.5, 1.5, 4)
        a = jac(q, tkr) @ qd
        b = Y_k(q, qd) @ tkr
        res["Yk"] = max(res["Yk"], np.max(np.abs(a - b)) / np.max(np.abs(a)))
        # J (true theta_k) vs central finite difference of the camera map
        h = 1e-6
        Jfd = np.column_stack([(camera(q + h * e, P) - camera(q - h * e, P)) / (2 * h)
                               for e in np.eye(2)])
        res["J_fd"] = max(res["J_fd"], np.max(np.abs(Jfd - jac(q, tk))) / np.max(np.abs(jac(q, tk))))
        # dJ/dq vs finite difference (used in (8))
        d1, d2 = jac_dq(q, tkr)
        for d, e in ((d1, [1, 0]), (d2, [0, 1])):
            e = np.array(e, float)
            fd = (jac(q + h * e, tkr) - jac(q - h * e, tkr)) / (2 * h)
            res["J_fd"] = max(res["J_fd"], np.max(np.abs(fd - d)) / np.max(np.abs(d) + 1e-300))
        # M' - 2C skew-symmetric
        Md = sum((inertia(q + h * e, td) - inertia(q - h * e, td)) / (2 * h) * qd[i]
                 for i, e in enumerate(np.eye(2)))
        N = Md - 2 * coriolis(q, qd, td)
        res["skew"] = max(res["skew"], np.max(np.abs(N + N.T)) / np.max(np.abs(Md) + 1e-300))
    # Lyapunov identity dV/dt along f == -y^T A y
    worst = []
    for mode in ("tracking", "setpoint"):
        Pm = dataclasses.replace(P, mode=mode)
        m = 0.0
        for _ in range(n):
            t, z = random_state(rng, Pm)
            f = rhs(t, z, Pm)
            # step h relative to the state's variation speed; Richardson-extrapolated
            # central differences (O(h^4)) keep truncation well below 1e-6.
            scale = np.max(np.abs(f) / (np.abs(z) + 1.0))
            h = 1e-3 / max(scale, 1.0)
            def cd(hh):
                return (lyapunov(t + hh, z + hh * f, Pm) - lyapunov(t - hh, z - hh * f, Pm)) / (2 * hh)
            dV = (4 * cd(h / 2) - cd(h)) / 3
            W = lyapunov_dot(t, z, Pm)
            # relative to the magnitude of the terms that cancel in dV/dt
            m = max(m, abs(dV - W) / max(abs(W), 1e-12))
            worst.append((abs(dV - W) / max(abs(W), 1e-12), mode, t))
        res["lyap_" + mode] = m
    res["lyap"] = max(res["lyap_tracking"], res["lyap_setpoint"])
    x_init = camera(P.q0, P)
    res["x0"] = np.max(np.abs(x_init - np.array([862.84, 553.55])))
    if verbose:
        print("self-check (%d random states each, seed %d):" % (n, seed))
        print("  Y_r theta_d - (M q_r'' + C q_r' + G)   max rel  %.3e" % res["regressor"])
        print("  J(q,th_k) q' - Y_k th_k                max rel  %.3e" % res["Yk"])
        print("  J, dJ/dq vs finite diff (h=1e-6)       max rel  %.3e" % res["J_fd"])
        print("  M' - 2C skew                           max rel  %.3e" % res["skew"])
        print("  dV/dt (FD along f) + y'Ay, tracking    max rel  %.3e" % res["lyap_tracking"])
        print("  dV/dt (FD along f) + y'Ay, setpoint    max rel  %.3e" % res["lyap_setpoint"])
        print("  x(0) = %s  (paper 862.84, 553.55; max abs diff %.3f)" % (x_init, res["x0"]))
        print("  true theta_d =", P.theta_d, " theta_k =", P.theta_k)
    return res


# ---------------------------------------------------------------------------
# Comparison laws (docs/controllers.md, sections 2-4)
# ---------------------------------------------------------------------------
# Written from the laws' stated forms (docs/controllers.md, docs/model.md) only.  Notation:
# Dx = x - x_d (measured image error; x = camera(q) includes x0), Dx' = x' - x_d' with
# the ideal camera's x' = J(q, theta_k) q' (TRUE theta_k), theta~ = theta^ - theta.
# Every signals function takes an optional collection `flip` of term names whose sign is
# reversed: only for `selfcheck TYPE`, to show that the stated V' identity is sharp.

def _sg(flip, name):
    """-1 if the term `name` is to be sign-flipped, else +1."""
    return -1.0 if flip and name in flip else 1.0


def _diag(gamma, n):
    """Diagonal of Gamma from a config value of 1 (times I_n) or n entries."""
    g = np.atleast_1d(np.asarray(gamma, float))
    return np.broadcast_to(g, (n,)).astype(float)


def jac_dot_q(q, qd, tk):
    """sum_i dJ/dq_i q_i' of J(q, tk), tk held fixed."""
    d1, d2 = jac_dq(q, tk)
    return d1 * qd[0] + d2 * qd[1]


def Y_g(q, g):
    """Gravity regressor of 1c: G(q) = Y_g(q) [t4, t5],  Y_g = g [[c1, c12], [0, c12]]."""
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    return g * np.array([[c1, c12], [0.0, c12]])


def gamma_g(P: Params):
    """Gamma_g of 1c: entries 4 and 5 (1-based) of controller.gamma_d."""
    return _diag(P.gamma_d, 5)[3:5]


def _closed_loop(z, tau, P, est_dot):
    """z' = [q', M^-1 (tau - C q' - G) (true theta_d), estimate rates...]."""
    q, qd = z[0:2], z[2:4]
    return np.concatenate([qd, plant_accel(q, qd, tau, P)] + list(est_dot))


def _image_errors(t, q, qd, P):
    """x, x_d, Dx = x - x_d, x' = J(q, theta_k) q' (ideal camera), Dx' = x' - x_d', x_d''."""
    xd, xdd, xddd = desired(t, P)
    x = camera(q, P)
    xdot = jac(q, P.theta_k) @ qd
    return x, xd, x - xd, xdot, xdot - xdd, xdd, xddd


# ---- 1b slotine_li_known_kinematics: z = [q, q', theta_d^]  (9) ------------
SL_BLOCKS = {"q": slice(0, 2), "qdot": slice(2, 4), "theta_d_hat": slice(4, 9)}
SL_FLIPS = ("qr_alpha", "qrdd_alpha", "qrdd_Jdot", "tau_J", "tau_kp", "tau_Y", "upd_d")


def sl_signals(t, z, P: Params, flip=()):
    """1b:  q_r' = J^-1 (x_d' - alpha Dx),  q_r'' = J^-1 (x_d'' - alpha Dx') - J^-1 J' q_r',
    s = q' - q_r',  tau = -J^T (kv Dx' + kp Dx) + Y_r theta_d^,  theta_d^' = -Gamma_d Y_r^T s,
    J = J(q, theta_k) exact, J' = sum_i dJ/dq_i q_i'."""
    q, qd, tdh = z[0:2], z[2:4], z[4:9]
    x, xd, dx, xdot, dxd, xdd, xddd = _image_errors(t, q, qd, P)
    J = jac(q, P.theta_k)
    Jd = jac_dot_q(q, qd, P.theta_k)
    qrd = np.linalg.solve(J, xdd - _sg(flip, "qr_alpha") * P.alpha * dx)
    qrdd = np.linalg.solve(J, xddd - _sg(flip, "qrdd_alpha") * P.alpha * dxd
                           - _sg(flip, "qrdd_Jdot") * Jd @ qrd)
    s = qd - qrd
    Yr = Y_r(q, qd, qrd, qrdd, P.g)
    tau = (-_sg(flip, "tau_J") * J.T @ (P.kv * dxd + _sg(flip, "tau_kp") * P.kp * dx)
           + _sg(flip, "tau_Y") * Yr @ tdh)
    tdhd = -_sg(flip, "upd_d") * _diag(P.gamma_d, 5) * (Yr.T @ s)
    return dict(x=x, x_d=xd, dx=dx, xdot=xdot, dxd=dxd, J=J, qr_dot=qrd, qr_ddot=qrdd,
                s=s, Y_r=Yr, tau=tau, theta_d_hat_dot=tdhd, det_J=np.linalg.det(J))


def sl_rhs(t, z, P: Params, flip=()):
    c = sl_signals(t, z, P, flip)
    return _closed_loop(z, c["tau"], P, [c["theta_d_hat_dot"]])


def sl_initial_state(P: Params):
    return np.concatenate([P.q0, P.qd0, _diag(P.theta_d_hat0, 5)])


def sl_lyapunov(t, z, P: Params, flip=()):
    """V = 1/2 s^T M s + 1/2 (kp + alpha kv) |Dx|^2 + 1/2 theta_d~^T Gamma_d^-1 theta_d~."""
    c = sl_signals(t, z, P, flip)
    s, dx = c["s"], c["dx"]
    tdt = z[4:9] - P.theta_d
    return (0.5 * s @ inertia(z[0:2], P.theta_d) @ s + 0.5 * (P.kp + P.alpha * P.kv) * dx @ dx
            + 0.5 * np.sum(tdt ** 2 / _diag(P.gamma_d, 5)))


def sl_lyapunov_dot(t, z, P: Params, flip=()):
    """Stated V' = -kv |Dx'|^2 - alpha kp |Dx|^2."""
    c = sl_signals(t, z, P, flip)
    return -P.kv * c["dxd"] @ c["dxd"] - P.alpha * P.kp * c["dx"] @ c["dx"]


def sl_random_state(rng, P: Params, t_range=(0.0, 10.0)):
    while True:
        q = rng.uniform(-np.pi, np.pi, 2)
        if abs(np.sin(q[1])) > 0.2:        # det J = v1 v2 l1 l2 sin q2
            break
    z = np.concatenate([q, rng.normal(0, 2, 2), P.theta_d * rng.uniform(0.2, 1.8, 5)])
    return rng.uniform(*t_range), z


# ---- 1a cheah_liu_slotine_2006: z = [q, q', theta_d^, theta_k^]  (13) ------
CLS_BLOCKS = {"q": slice(0, 2), "qdot": slice(2, 4), "theta_d_hat": slice(4, 9),
              "theta_k_hat": slice(9, 13)}
CLS_FLIPS = ("qr_alpha", "qrdd_alpha", "qrdd_Jhdot", "Jhdot_theta", "tau_J", "tau_kp",
             "tau_ks", "tau_Y", "upd_d", "upd_k", "upd_k_kp")


def cls_signals(t, z, P: Params, flip=()):
    """1a:  J^ = J(q, theta_k^),  q_r' = J^^-1 (x_d' - alpha Dx),
    q_r'' = J^^-1 (x_d'' - alpha Dx') - J^^-1 J^' q_r',  J^' = sum_i dJ/dq_i(theta_k^) q_i'
    + J(q, theta_k^'),  s = q' - q_r',  tau = -J^^T (kv Dx' + kp Dx) - k_s s + Y_r theta_d^,
    theta_d^' = -Gamma_d Y_r^T s,  theta_k^' = +Gamma_k Y_k(q, q')^T (kv Dx' + kp Dx);
    Dx' from the ideal camera x' = J(q, theta_k) q' (true theta_k)."""
    q, qd, tdh, tkh = z[0:2], z[2:4], z[4:9], z[9:13]
    x, xd, dx, xdot, dxd, xdd, xddd = _image_errors(t, q, qd, P)
    Jh = jac(q, tkh)
    tkhd = _sg(flip, "upd_k") * _diag(P.gamma_k, 4) * (
        Y_k(q, qd).T @ (P.kv * dxd + _sg(flip, "upd_k_kp") * P.kp * dx))
    Jhd = jac_dot_q(q, qd, tkh) + _sg(flip, "Jhdot_theta") * jac(q, tkhd)
    qrd = np.linalg.solve(Jh, xdd - _sg(flip, "qr_alpha") * P.alpha * dx)
    qrdd = np.linalg.solve(Jh, xddd - _sg(flip, "qrdd_alpha") * P.alpha * dxd
                           - _sg(flip, "qrdd_Jhdot") * Jhd @ qrd)
    s = qd - qrd
    Yr = Y_r(q, qd, qrd, qrdd, P.g)
    tau = (-_sg(flip, "tau_J") * Jh.T @ (P.kv * dxd + _sg(flip, "tau_kp") * P.kp * dx)
           - _sg(flip, "tau_ks") * P.k_s * s + _sg(flip, "tau_Y") * Yr @ tdh)
    tdhd = -_sg(flip, "upd_d") * _diag(P.gamma_d, 5) * (Yr.T @ s)
    return dict(x=x, x_d=xd, dx=dx, xdot=xdot, dxd=dxd, J_hat=Jh, J_hat_dot=Jhd,
                qr_dot=qrd, qr_ddot=qrdd, s=s, Y_r=Yr, tau=tau, theta_d_hat_dot=tdhd,
                theta_k_hat_dot=tkhd, det_J_hat=np.linalg.det(Jh))


def cls_rhs(t, z, P: Params, flip=()):
    c = cls_signals(t, z, P, flip)
    return _closed_loop(z, c["tau"], P, [c["theta_d_hat_dot"], c["theta_k_hat_dot"]])


def cls_initial_state(P: Params):
    return np.concatenate([P.q0, P.qd0, _diag(P.theta_d_hat0, 5), _diag(P.theta_k_hat0, 4)])


def cls_lyapunov(t, z, P: Params, flip=()):
    """V = 1/2 s^T M s + 1/2 (kp + alpha kv) |Dx|^2 + 1/2 theta_d~^T Gamma_d^-1 theta_d~
    + 1/2 theta_k~^T Gamma_k^-1 theta_k~."""
    c = cls_signals(t, z, P, flip)
    s, dx = c["s"], c["dx"]
    tdt = z[4:9] - P.theta_d
    tkt = z[9:13] - P.theta_k
    return (0.5 * s @ inertia(z[0:2], P.theta_d) @ s + 0.5 * (P.kp + P.alpha * P.kv) * dx @ dx
            + 0.5 * np.sum(tdt ** 2 / _diag(P.gamma_d, 5))
            + 0.5 * np.sum(tkt ** 2 / _diag(P.gamma_k, 4)))


def cls_lyapunov_dot(t, z, P: Params, flip=()):
    """Stated V' = -k_s |s|^2 - kv |Dx'|^2 - alpha kp |Dx|^2."""
    c = cls_signals(t, z, P, flip)
    return (-P.k_s * c["s"] @ c["s"] - P.kv * c["dxd"] @ c["dxd"]
            - P.alpha * P.kp * c["dx"] @ c["dx"])


def cls_random_state(rng, P: Params, t_range=(0.0, 10.0)):
    while True:
        q = rng.uniform(-np.pi, np.pi, 2)
        tkh = P.theta_k * rng.uniform(0.5, 1.5, 4)
        if abs(np.linalg.det(jac(q, tkh))) > 0.2 * P.v1 * P.v2 * P.l1 * P.l2:
            break
    z = np.concatenate([q, rng.normal(0, 2, 2), P.theta_d * rng.uniform(0.2, 1.8, 5), tkh])
    return rng.uniform(*t_range), z


# ---- 1c transpose_jacobian_adaptive: z = [q, q', theta_k^, theta_g^]  (10) --
TJ_BLOCKS = {"q": slice(0, 2), "qdot": slice(2, 4), "theta_k_hat": slice(4, 8),
             "theta_g_hat": slice(8, 10)}
TJ_FLIPS = ("tau_J", "tau_kd", "tau_Yg", "upd_k", "upd_g")


def tj_signals(t, z, P: Params, flip=()):
    """1c (constant x_d only):  J^ = J(q, theta_k^),  tau = -J^^T kp Dx - kd q' + Y_g(q) theta_g^,
    theta_k^' = +Gamma_k Y_k(q, q')^T kp Dx,  theta_g^' = -Gamma_g Y_g^T q'."""
    if P.mode != "setpoint":
        raise ValueError("transpose_jacobian_adaptive is a set-point law (mode %s)" % P.mode)
    q, qd, tkh, tgh = z[0:2], z[2:4], z[4:8], z[8:10]
    x, xd, dx, xdot, dxd, _, _ = _image_errors(t, q, qd, P)
    Jh = jac(q, tkh)
    Yg = Y_g(q, P.g)
    tau = (-_sg(flip, "tau_J") * P.kp * Jh.T @ dx - _sg(flip, "tau_kd") * P.kd * qd
           + _sg(flip, "tau_Yg") * Yg @ tgh)
    tkhd = _sg(flip, "upd_k") * _diag(P.gamma_k, 4) * (Y_k(q, qd).T @ (P.kp * dx))
    tghd = -_sg(flip, "upd_g") * gamma_g(P) * (Yg.T @ qd)
    return dict(x=x, x_d=xd, dx=dx, xdot=xdot, J_hat=Jh, Y_g=Yg, tau=tau,
                theta_k_hat_dot=tkhd, theta_g_hat_dot=tghd, det_J_hat=np.linalg.det(Jh))


def tj_rhs(t, z, P: Params, flip=()):
    c = tj_signals(t, z, P, flip)
    return _closed_loop(z, c["tau"], P, [c["theta_k_hat_dot"], c["theta_g_hat_dot"]])


def tj_theta_g(P: Params):
    """True theta_g = [t4, t5]."""
    return P.theta_d[3:5]


def tj_initial_state(P: Params):
    """theta_g^(0) = entries 4, 5 (1-based) of initial.theta_d_hat."""
    return np.concatenate([P.q0, P.qd0, _diag(P.theta_k_hat0, 4),
                           _diag(P.theta_d_hat0, 5)[3:5]])


def tj_lyapunov(t, z, P: Params, flip=()):
    """V = 1/2 q'^T M q' + 1/2 kp |Dx|^2 + 1/2 theta_k~^T Gamma_k^-1 theta_k~
    + 1/2 theta_g~^T Gamma_g^-1 theta_g~."""
    q, qd = z[0:2], z[2:4]
    dx = camera(q, P) - desired(t, P)[0]
    tkt = z[4:8] - P.theta_k
    tgt = z[8:10] - tj_theta_g(P)
    return (0.5 * qd @ inertia(q, P.theta_d) @ qd + 0.5 * P.kp * dx @ dx
            + 0.5 * np.sum(tkt ** 2 / _diag(P.gamma_k, 4))
            + 0.5 * np.sum(tgt ** 2 / gamma_g(P)))


def tj_lyapunov_dot(t, z, P: Params, flip=()):
    """Stated V' = -kd |q'|^2."""
    return -P.kd * z[2:4] @ z[2:4]


def tj_random_state(rng, P: Params, t_range=(0.0, 10.0)):
    z = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.normal(0, 2, 2),
                        P.theta_k * rng.uniform(0.2, 1.8, 4),
                        tj_theta_g(P) * rng.uniform(0.2, 1.8, 2)])
    return rng.uniform(*t_range), z


@dataclass(frozen=True)
class Law:
    """One control law of the reference: its state blocks (in state order), vector field,
    initial state, V, stated V', random states for the self-check, the sign names the
    self-check flips, the trajectory modes it supports and its per-state atol scale."""
    name: str
    blocks: dict
    rhs: object
    initial_state: object
    lyapunov: object
    lyapunov_dot: object
    random_state: object = None
    flips: tuple = ()
    modes: tuple = ("tracking", "setpoint")
    scale: np.ndarray = None
    keys: tuple = ()                 # [controller] keys the law reads (besides type)
    vdot_text: str = ""
    method: str = "Radau"            # compare's default integrator for this law
    dt: float = 0.1                  # compare's default sample spacing, s

    @property
    def nstate(self):
        return max(sl.stop for sl in self.blocks.values())


# per-block state scales for the absolute tolerance (as STATE_SCALE for yih_wu_2020)
BLOCK_SCALE = {"q": 1.0, "qdot": 10.0, "x_hat": 1e3, "theta_d_hat": 1.0, "theta_k_hat": 1e3,
               "theta_g_hat": 1.0}


def _scale(blocks):
    s = np.empty(max(sl.stop for sl in blocks.values()))
    for name, sl in blocks.items():
        s[sl] = BLOCK_SCALE[name]
    return s


def selfcheck_law(law, n=200, seed=1, verbose=True):
    """dV/dt along the reference's own vector field (Richardson-extrapolated central
    differences, as in selfcheck()) against the stated V', at n random states per mode,
    for the paper's gains and for a 'varied' gain set (kp, kv of order 1e-3 so that the
    image terms and the dynamic terms of V' are of similar size, non-uniform Gamma
    diagonals, k_s > 0); then, on the varied set, with each sign of law.flips reversed in
    the field.  Residuals: |dV/dt - V'_stated| relative to |V'_stated| and relative to
    C = sum_i |dV/dz_i f_i| + |dV/dt|_z (the size of the terms that cancel; the
    finite-difference error scales with C, so this is the pass/fail measure; rel |V'| is
    ill-conditioned where V'_stated ~ 0, e.g. q' ~ 0 in 1c)."""
    rng = np.random.default_rng(seed)
    paper = Params()
    varied = dataclasses.replace(
        paper, kp=2e-3, kv=3e-4, alpha=6.5, k_s=0.8, kd=3.0,
        gamma_d=np.array([0.5, 1.3, 0.2, 2.1, 0.7]),
        gamma_k=np.array([100.0, 40.0, 250.0, 70.0]))

    def one(P, t, z, flip):
        f = law.rhs(t, z, P, flip)
        V = lambda tt, zz: law.lyapunov(tt, zz, P, flip)  # noqa: E731
        scale = np.max(np.abs(f) / (np.abs(z) + 1.0))
        h = 1e-3 / max(scale, 1.0)

        def cd(hh, dz=f, dt=1.0):
            return (V(t + hh * dt, z + hh * dz) - V(t - hh * dt, z - hh * dz)) / (2 * hh)
        dV = (4 * cd(h / 2) - cd(h)) / 3
        W = law.lyapunov_dot(t, z, P, flip)
        C = abs(cd(h, np.zeros_like(z), 1.0))
        for i in range(len(z)):
            e = np.zeros_like(z)
            e[i] = f[i]
            C += abs(cd(h, e, 0.0))
        return abs(dV - W) / max(abs(W), 1e-12), abs(dV - W) / max(C, 1e-300)

    res = {}
    states = {m: [law.random_state(rng, dataclasses.replace(paper, mode=m)) for _ in range(n)]
              for m in law.modes}
    for label, P0 in (("paper", paper), ("varied", varied)):
        for m in law.modes:
            P = dataclasses.replace(P0, mode=m)
            r = np.array([one(P, t, z, ()) for t, z in states[m]])
            res[(label, m)] = (r[:, 0].max(), np.median(r[:, 0]), r[:, 1].max(),
                               np.median(r[:, 1]))
    flips = {}
    for name in law.flips:
        rs = []
        for m in law.modes:
            P = dataclasses.replace(varied, mode=m)
            rs += [one(P, t, z, (name,)) for t, z in states[m]]
        rs = np.array(rs)
        flips[name] = (np.median(rs[:, 0]), np.median(rs[:, 1]), rs[:, 1].min())
    if verbose:
        print("V' self-check of %s (%d random states per mode, seed %d)" % (law.name, n, seed))
        print("  stated V' = %s" % law.vdot_text)
        print("  residual |dV/dt(FD along f) - V'_stated|, relative to |V'_stated| and to the"
              " cancelling terms C:")
        for (label, m), (mx, md, mc, mcd) in res.items():
            print("    %-6s gains, %-8s  rel|V'| max %.2e median %.2e   rel C max %.2e "
                  "median %.2e" % (label, m, mx, md, mc, mcd))
        base = max(v[2] for (label, m), v in res.items() if label == "varied")
        print("  one sign flipped in the vector field (varied gains, all modes of the law; "
              "unflipped rel C max there %.2e):" % base)
        for name, (md, mcd, mcn) in flips.items():
            print("    flip %-12s  rel|V'| median %.2e   rel C median %.2e min %.2e  "
                  "(min / unflipped max %.1e)%s" % (
                      name, md, mcd, mcn, mcn / base,
                      "" if mcd > 1e-3 and mcn > 100 * base else "   <-- NOT broken"))
    return res, flips


# ---------------------------------------------------------------------------
# Integration
# ---------------------------------------------------------------------------
STATE_SCALE = np.array([1, 1, 10, 10, 1e3, 1e3, 1, 1, 1, 1, 1, 1e3, 1e3, 1e3, 1e3], float)


def default_atol(rtol, scale=None):
    return rtol * 1e-2 * (STATE_SCALE if scale is None else scale)


YW_LAW = Law("yih_wu_2020", BLOCKS, rhs, initial_state,
             lambda t, z, P, flip=(): lyapunov(t, z, P),
             lambda t, z, P, flip=(): lyapunov_dot(t, z, P),
             scale=STATE_SCALE, vdot_text="-y^T A y (24)")
LAWS = {
    "yih_wu_2020": YW_LAW,
    "slotine_li_known_kinematics": Law(
        "slotine_li_known_kinematics", SL_BLOCKS, sl_rhs, sl_initial_state, sl_lyapunov,
        sl_lyapunov_dot, sl_random_state, SL_FLIPS, scale=_scale(SL_BLOCKS),
        keys=("kp", "kv", "alpha", "gamma_d"),
        vdot_text="-kv |Dx'|^2 - alpha kp |Dx|^2"),
    "cheah_liu_slotine_2006": Law(
        "cheah_liu_slotine_2006", CLS_BLOCKS, cls_rhs, cls_initial_state, cls_lyapunov,
        cls_lyapunov_dot, cls_random_state, CLS_FLIPS, scale=_scale(CLS_BLOCKS),
        keys=("kp", "kv", "alpha", "k_s", "gamma_d", "gamma_k"),
        vdot_text="-k_s |s|^2 - kv |Dx'|^2 - alpha kp |Dx|^2"),
    "transpose_jacobian_adaptive": Law(
        "transpose_jacobian_adaptive", TJ_BLOCKS, tj_rhs, tj_initial_state, tj_lyapunov,
        tj_lyapunov_dot, tj_random_state, TJ_FLIPS, modes=("setpoint",),
        scale=_scale(TJ_BLOCKS), keys=("kp", "kd", "gamma_k", "gamma_d"),
        vdot_text="-kd |q'|^2",
        # with pixel gains through J^^T and joint damping only, the loop is a lightly damped
        # ~500 rad/s oscillator, not stiff: Radau's finite-difference Jacobians make it ~10x
        # slower than DOP853 at the same tolerance
        method="DOP853",
        # the default joint damping (kd 1000 in atc) ends the transient within ~50 ms and
        # q' is ~1e-8 rad/s by t = 0.1 s: 0.1 s samples would compare rounding noise
        # (relative to max|q'| ~ 1e-8); compare every sample of a 1 kHz file instead
        dt=0.001),
}


def simulate(P: Params, t_final, rtol=1e-10, method="Radau", atol=None, t_eval=None,
             segmented=False, law=None):
    """Integrate z' = f(t, z) with scipy.integrate.solve_ivp.

    If segmented, integrate each interval between consecutive t_eval points with a
    separate solve_ivp call (each sample is a step endpoint: no dense-output error;
    the final state of one call is the initial state of the next).
    law: a Law of LAWS (default yih_wu_2020, whose state has 15 numbers).
    Returns (t, Z (len(t) x nstate), ncall, wall, sol_or_None, status_message), where
    ncall counts every call of the RHS, including those scipy makes to build
    finite-difference Jacobians (which scipy's own nfev leaves out).
    """
    from scipy.integrate import solve_ivp
    if law is None:
        law = YW_LAW
    if atol is None:
        atol = default_atol(rtol, law.scale)
    z0 = law.initial_state(P)
    ncall = [0]
    field_ = law.rhs

    def f(t, z):
        ncall[0] += 1
        return field_(t, z, P)
    w0 = time.perf_counter()
    if t_eval is None:
        t_eval = np.linspace(0.0, t_final, int(round(t_final * 1000)) + 1)
    if not segmented:
        sol = solve_ivp(f, (0.0, t_final), z0, method=method, rtol=rtol, atol=atol,
                        t_eval=t_eval)
        wall = time.perf_counter() - w0
        sol.ncall = ncall[0]
        return sol.t, sol.y.T, ncall[0], wall, sol, sol.message
    Z = [z0]
    nfev = 0
    z = z0
    msg = "ok"
    for a, b in zip(t_eval[:-1], t_eval[1:]):
        sol = solve_ivp(f, (a, b), z, method=method, rtol=rtol, atol=atol)
        nfev += sol.nfev
        if sol.status != 0:
            msg = sol.message
            break
        z = sol.y[:, -1]
        Z.append(z)
    wall = time.perf_counter() - w0
    return np.asarray(t_eval[:len(Z)]), np.array(Z), ncall[0], wall, None, msg


def derived(t, Z, P: Params):
    """V, -y'Ay, |x - x_d|, |x - x_hat| along a sampled trajectory."""
    V = np.array([lyapunov(ti, zi, P) for ti, zi in zip(t, Z)])
    Vd = np.array([lyapunov_dot(ti, zi, P) for ti, zi in zip(t, Z)])
    ex = np.array([np.linalg.norm(camera(zi[IQ], P) - desired(ti, P)[0]) for ti, zi in zip(t, Z)])
    xt = np.array([np.linalg.norm(camera(zi[IQ], P) - zi[IXH]) for zi in Z])
    return V, Vd, ex, xt


def cmd_simulate(a):
    P = Params(mode=a.mode)
    atol = None if a.atol is None else a.atol * STATE_SCALE
    t, Z, nfev, wall, sol, msg = simulate(P, a.t_final, a.rtol, a.method, atol)
    zf = Z[-1]
    tf = t[-1]
    print("mode %s  method %s  rtol %g  atol %s  t_final %g  (%s)" % (
        a.mode, a.method, a.rtol, "rtol*1e-2*scale" if a.atol is None else "%g*scale" % a.atol,
        tf, msg))
    labels = ["q1", "q2", "q1'", "q2'", "xh1", "xh2", "td1", "td2", "td3", "td4", "td5",
              "tk1", "tk2", "tk3", "tk4"]
    print("z(t_final) =")
    for l, v in zip(labels, zf):
        print("  %-4s %.12g" % (l, v))
    xf = camera(zf[IQ], P)
    print("|x - x_d|(t_final)    = %.6e" % np.linalg.norm(xf - desired(tf, P)[0]))
    print("|x - x_hat|(t_final)  = %.6e" % np.linalg.norm(xf - zf[IXH]))
    print("theta_k_hat(t_final)  = %s   (true %s)" % (
        " ".join("%.9g" % v for v in zf[ITK]), P.theta_k))
    print("V(0) = %.12g   V(t_final) = %.12g" % (lyapunov(0.0, Z[0], P), lyapunov(tf, zf, P)))
    print("RHS evaluations %d in total (scipy nfev %s excludes FD-Jacobian calls; "
          "njev %s, nlu %s)   wall %.2f s" % (
              nfev, getattr(sol, "nfev", "?"), getattr(sol, "njev", "?"),
              getattr(sol, "nlu", "?"), wall))
    if a.out:
        V, Vd, ex, xt = derived(t, Z, P)
        tau = np.array([controller(ti, zi, P)["tau"] for ti, zi in zip(t, Z)])
        np.savez(a.out, t=t, z=Z, V=V, Vdot=Vd, e_x_norm=ex, x_tilde_norm=xt, tau=tau,
                 rtol=a.rtol, method=a.method, mode=a.mode)
        print("peak |tau| = %.4e N m" % np.max(np.abs(tau)))
        print("wrote", a.out)
    return 0


# ---------------------------------------------------------------------------
# Comparison with an atc HDF5 run file
# ---------------------------------------------------------------------------
def _vec(s):
    return np.array([float(v) for v in s.split()])


def params_from_config(text):
    """Params from the /config INI text of an atc file; only 'type' of [trajectory]
    is required, other known keys override the defaults if present.  Returns
    (Params, list of notes)."""
    cp = configparser.ConfigParser()
    cp.read_string(text)
    typ = cp.get("trajectory", "type").strip()
    mode = {"circle": "tracking", "tracking": "tracking", "setpoint": "setpoint",
            "set-point": "setpoint"}[typ]
    P = Params(mode=mode)
    notes = []
    kw = {}
    def get(sec, key, conv, attr):
        if cp.has_option(sec, key):
            kw[attr] = conv(cp.get(sec, key))
    for k in ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g"):
        get("robot", k, float, k)
    get("camera", "v1", float, "v1")
    get("camera", "v2", float, "v2")
    get("camera", "x0", _vec, "x0")
    for k in ("kp", "kv", "alpha"):
        get("controller", k, float, k)
    get("controller", "lambda", float, "lam")
    get("controller", "gamma_d", _vec, "gamma_d")
    get("controller", "gamma_k", _vec, "gamma_k")
    get("controller", "k_s", float, "k_s")
    get("controller", "kd", float, "kd")
    get("initial", "q", _vec, "q0")
    get("initial", "qdot", _vec, "qd0")
    get("initial", "x_tilde", _vec, "x_tilde0")
    get("initial", "theta_d_hat", _vec, "theta_d_hat0")
    get("initial", "theta_k_hat", _vec, "theta_k_hat0")
    get("trajectory", "center", _vec, "center")
    get("trajectory", "radius", _vec, "radius")
    get("trajectory", "omega", float, "omega")
    get("trajectory", "point", _vec, "point")
    P = dataclasses.replace(P, **kw)
    if cp.has_option("trajectory", "offset") and np.any(_vec(cp.get("trajectory", "offset")) != 0):
        notes.append("WARNING: [trajectory] offset = %s is nonzero and not modelled here"
                     % cp.get("trajectory", "offset"))
    if cp.has_option("controller", "mutation") and cp.get("controller", "mutation").strip() != "none":
        notes.append("WARNING: [controller] mutation = %s (reference implements the unmutated law)"
                     % cp.get("controller", "mutation").strip())
    D = Params(mode=mode)
    for f_ in dataclasses.fields(Params):
        a_, b_ = getattr(P, f_.name), getattr(D, f_.name)
        if isinstance(a_, str):
            continue
        if not np.allclose(a_, b_, rtol=1e-14, atol=0):
            notes.append("config differs from default: %s = %s (default %s)" % (f_.name, a_, b_))
    return P, notes


REFERENCE_CONTROLLER = "yih_wu_2020"   # the paper's law; LAWS holds every implemented one


class CompareRefused(Exception):
    """The file cannot be compared with this reference (exit 2)."""


def read_atc_run(path):
    """(law, config text, time, stored state blocks, V, claimed V', row info) of run 0
    of an atc run file, through analysis/atc_h5.py (atc.run/2 by the names the
    file declares; atc.run/1 mapped to the same view).  Raises CompareRefused
    for a file this reference does not implement or cannot read.  V and the
    claimed V' are required for yih_wu_2020; for the other laws they are None
    when the file does not hold them."""
    import os
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import atc_h5
    try:
        run = atc_h5.open_run(path, 0)
    except atc_h5.AtcFileError as exc:
        raise CompareRefused(str(exc)) from None
    if run.controller not in LAWS:
        raise CompareRefused(
            "%s: controller %s: this reference implements only %s "
            "(the file's state blocks are %s)" % (
                path, run.controller, ", ".join(LAWS),
                " ".join(run.block_names) or "not stored"))
    law = LAWS[run.controller]
    if run.config is None:
        raise CompareRefused("%s: missing dataset /config" % path)
    if not run.has_trajectories:
        raise CompareRefused("%s: no stored states to compare (save = %s)" % (
            path, run.attrs.get("save", "?")))
    want = [(name, sl.stop - sl.start) for name, sl in law.blocks.items()]
    have = [(b.name, b.size) for b in run.blocks]
    if have != want:
        raise CompareRefused(
            "%s: state blocks %s, expected %s (the %s state layout)" % (
                path, " ".join("%s(%d)" % b for b in have) or "(none stored)",
                " ".join("%s(%d)" % b for b in want), law.name))
    if law is YW_LAW:
        try:
            run.require("V", "V_rate_claimed")
        except atc_h5.AtcFileError as exc:
            raise CompareRefused(str(exc)) from None
    A = {name: run[name] for name in law.blocks}
    V = run["V"] if "V" in run else None
    Vd = run["V_rate_claimed"] if "V_rate_claimed" in run else None
    return law, run.config, run.time, A, V, Vd, run.info


def cmd_compare(a):
    try:
        law, cfg, T, A, AV, AVd, info = read_atc_run(a.file)
    except CompareRefused as exc:
        print("reference_closed_loop.py compare: error: %s" % exc, file=sys.stderr)
        return 2
    try:
        print("atc run 0: status %s t_end %g steps %d rhs_evals %d wall %.3f s" % (
            info["status"], info["t_end"], info["steps"], info["rhs_evals"],
            info["wall_time_s"]))
    except (KeyError, TypeError, ValueError):
        pass
    P, notes = params_from_config(cfg)
    if P.mode not in law.modes:
        print("reference_closed_loop.py compare: error: %s: controller %s supports only %s "
              "(trajectory mode %s)" % (a.file, law.name, "/".join(law.modes), P.mode),
              file=sys.stderr)
        return 2
    if law is not YW_LAW:
        print("controller %s (state %s, %d numbers)" % (
            law.name, " ".join(law.blocks), law.nstate))
        cp = configparser.ConfigParser()
        cp.read_string(cfg)
        for k in law.keys:
            if not cp.has_option("controller", k):
                notes.append("WARNING: [controller] %s absent from /config; using the "
                             "reference default %s" % (k, getattr(Params(), k)))
    for n in notes:
        print(n)
    if a.dt is None:
        a.dt = law.dt
    # common sample times: every a.dt seconds (matched to the file's time grid)
    tf = T[-1] if np.all(np.isfinite(A["q"][-1])) else T[np.isfinite(A["q"][:, 0])][-1]
    grid = np.arange(0.0, tf + 1e-9, a.dt)
    idx = np.array([np.argmin(np.abs(T - g)) for g in grid])
    if np.max(np.abs(T[idx] - grid)) > 1e-9:
        print("note: file time grid does not contain the %g s samples exactly; using file times"
              % a.dt)
    ts = T[idx]
    print("file %s: mode %s, %d samples, t in [0, %g]; comparing at %d times (dt %g)"
          % (a.file, P.mode, len(T), tf, len(ts), a.dt))
    method = law.method if a.method == "auto" else a.method
    t, Z, nfev, wall, _, msg = simulate(P, ts[-1], a.rtol, method, t_eval=ts,
                                        segmented=True, law=law,
                                        atol=None if a.atol is None else a.atol * law.scale)
    print("reference: %s rtol %g, %d RHS evals, %.1f s wall (%s)" % (method, a.rtol, nfev, wall, msg))
    if len(t) < len(ts):
        print("reference integration stopped early at t = %g" % t[-1])
        ts, idx = ts[:len(t)], idx[:len(t)]
    ok = True
    print("%-12s %12s %12s %10s %10s   (rel = |diff| / max|block|)" % (
        "block", "max|diff|", "max rel", "at t", "max|ref|"))
    def report(name, ref, atc):
        nonlocal ok
        d = np.abs(np.atleast_2d(ref.T).T - np.atleast_2d(atc.T).T)
        scale = np.max(np.abs(ref))
        dm = np.max(d, axis=1) if d.ndim == 2 else d
        k = int(np.nanargmax(dm))
        rel = dm[k] / scale if scale > 0 else dm[k]
        if not np.isfinite(rel):
            rel = np.inf
        flag = "" if rel <= a.tol else "  <-- DISAGREES"
        print("%-12s %12.4e %12.4e %10.3f %10.4g%s" % (name, dm[k], rel, ts[k], scale, flag))
        if rel > a.tol:
            ok = False
            # where it starts: first sample with rel > tol, and growth per component
            first = np.argmax(dm / scale > a.tol)
            comp = np.abs(ref - atc).reshape(len(ts), -1)
            print("    first exceeds %.0e at t = %.3f; per-component max|diff| = %s" % (
                a.tol, ts[first], np.array2string(comp.max(axis=0), precision=3)))
        return rel
    for name, sl in law.blocks.items():
        report(name, Z[:, sl], A[name][idx])
    V = np.array([law.lyapunov(ti, zi, P) for ti, zi in zip(t, Z)])
    Vd = np.array([law.lyapunov_dot(ti, zi, P) for ti, zi in zip(t, Z)])
    if AV is not None:
        report("V", V, AV[idx])
    else:
        print("note: the file holds no channel V; not compared")
    if AVd is not None:
        report("V_rate_clm", Vd, AVd[idx])   # the file's V_rate_claimed (v1: Vdot), stated V'
    else:
        print("note: the file holds no channel V_rate_claimed; not compared")
    # Also check the file's own V and claimed V' against this module's formulas evaluated at
    # the file's states (separates "different trajectory" from "different formula").
    Zf = np.column_stack([A[n][idx] for n in law.blocks])
    Vf = np.array([law.lyapunov(ti, zi, P) for ti, zi in zip(ts, Zf)])
    Vdf = np.array([law.lyapunov_dot(ti, zi, P) for ti, zi in zip(ts, Zf)])
    print("formula check at the file's own states (not part of pass/fail):")
    if AV is not None:
        print("  V   : max rel %.3e" % (np.max(np.abs(Vf - AV[idx])) / np.max(np.abs(AV[idx]))))
    if AVd is not None:
        print("  V_rate_claimed (%s): max rel %.3e" % (
            "-y'Ay" if law is YW_LAW else law.vdot_text,
            np.max(np.abs(Vdf - AVd[idx])) / np.max(np.abs(AVd[idx]))))
    print("RESULT: %s (tolerance %.0e relative to each block's max magnitude)" % (
        "AGREE" if ok else "DISAGREE", a.tol))
    return 0 if ok else 1


def cmd_timing(a):
    rows = []
    for rtol in a.rtols:
        for m in a.methods:
            P = Params(mode=a.mode)
            t, Z, nfev, wall, sol, msg = simulate(P, a.t_final, rtol, m)
            rows.append((m, rtol, wall, nfev, Z[-1]))
            print("%-7s rtol %.0e  wall %7.2f s  RHS calls %8d  q(T) = %.10f %.10f  tk(T) = %s" % (
                m, rtol, wall, nfev, Z[-1][0], Z[-1][1],
                " ".join("%.6f" % v for v in Z[-1][ITK])), flush=True)
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("selfcheck")
    s.add_argument("type", nargs="?", default="yih_wu_2020", choices=list(LAWS),
                   help="controller type (default yih_wu_2020: the paper's checks)")
    s.add_argument("--n", type=int, default=200)
    s.add_argument("--seed", type=int, default=1)
    s = sub.add_parser("simulate")
    s.add_argument("--mode", choices=["tracking", "setpoint"], default="tracking")
    s.add_argument("--t-final", type=float, default=10.0)
    s.add_argument("--rtol", type=float, default=1e-10)
    s.add_argument("--atol", type=float, default=None,
                   help="absolute tolerance factor, multiplied by the per-state scale "
                        "(default rtol*1e-2)")
    s.add_argument("--method", choices=["BDF", "Radau", "LSODA", "DOP853", "RK45"], default="Radau")
    s.add_argument("--out", default=None)
    s = sub.add_parser("compare")
    s.add_argument("file")
    s.add_argument("--rtol", type=float, default=1e-10)
    s.add_argument("--atol", type=float, default=None)
    s.add_argument("--method", choices=["auto", "BDF", "Radau", "DOP853"], default="auto",
                   help="auto: Radau, except DOP853 for transpose_jacobian_adaptive")
    s.add_argument("--dt", type=float, default=None,
                   help="sample spacing, s (default 0.1; 0.001 for transpose_jacobian_adaptive)")
    s.add_argument("--tol", type=float, default=1e-5)
    s = sub.add_parser("timing")
    s.add_argument("--mode", choices=["tracking", "setpoint"], default="tracking")
    s.add_argument("--t-final", type=float, default=10.0)
    s.add_argument("--rtols", type=float, nargs="+", default=[1e-6, 1e-8])
    s.add_argument("--methods", nargs="+", default=["LSODA", "BDF", "Radau", "DOP853"])
    a = ap.parse_args(argv)
    if a.cmd == "selfcheck" and a.type != "yih_wu_2020":
        res, flips = selfcheck_law(LAWS[a.type], a.n, a.seed)
        base = max(v[2] for (label, m), v in res.items() if label == "varied")
        ok = (all(v[2] < 1e-6 for v in res.values())
              and all(v[1] > 1e-3 and v[2] > 100 * base for v in flips.values()))
        print("SELFCHECK %s: %s" % (a.type, "PASS" if ok else "FAIL"))
        return 0 if ok else 1
    if a.cmd == "selfcheck":
        r = selfcheck(a.n, a.seed)
        return 0 if (r["regressor"] < 1e-12 and r["Yk"] < 1e-12 and r["J_fd"] < 1e-6
                     and r["lyap"] < 1e-6) else 1
    if a.cmd == "simulate":
        return cmd_simulate(a)
    if a.cmd == "compare":
        return cmd_compare(a)
    if a.cmd == "timing":
        return cmd_timing(a)


if __name__ == "__main__":
    sys.exit(main())
