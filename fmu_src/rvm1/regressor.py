"""The joint-torque regressor: the dynamics are linear in the standard inertial parameters.

    tau = Y(q, qd, qdd) pi

``pi`` has 10 values per link i = 1..5 followed by 2 friction values per joint j:

* ``m_i, mx_i, my_i, mz_i`` - mass [kg] and first moment ``m_i c_i`` [kg·m] in frame i;
* ``XX_i, XY_i, YY_i, XZ_i, YZ_i, ZZ_i`` - the inertia tensor about the *origin* of
  frame i, in frame i's axes [kg·m²] (tensor entries: ``XY = -∫xy dm``);
* ``fv_j`` [N·m·s/rad] and ``fc_j`` [N·m] of the friction law of :mod:`rvm1.dynamics`,
  ``fv qd + fc tanh(qd / v_c)``, with the velocity scale ``v_c`` fixed (it enters
  non-linearly, so it is not identified).

With the inertia about the frame origin instead of the CoM the Newton-Euler equations of
a link are linear in its 10 values; this is also Pinocchio's dynamic-parameter convention
(same order), which the tests use as an oracle.

Y is built from the Newton-Euler recursion itself, vectorised over samples: the link
velocities and accelerations are prefix sums over the joints (as in
:mod:`rvm1.dynamics`); for link i, in its own axes, the force and the moment about its
origin are linear maps of its 10 parameters,

    f = m a + (alpha x + omega x omega x) (m c)
    n = -(a x) (m c) + (L(alpha) + omega x L(omega)) iota,

``a`` the origin's acceleration with gravity as a base acceleration, ``I v = L(v) iota``;
joint j takes ``z_j . sum_{i>=j} (n_i + (o_i - o_j) x f_i)``. The payload of a set is
merged into link 5 (``Robot.mass_eff`` ...), so :func:`parameters_from_robot` gives one
hand with the payload included.
"""

from __future__ import annotations

import numpy as np

from .kinematics import ALPHA
from .parameters import LINK_NAMES, N_JOINTS, Link, Robot, validate

__all__ = [
    "N_LINK_PARAMS",
    "N_PARAMS",
    "PARAMETER_NAMES",
    "PARAMETER_UNITS",
    "regressor",
    "parameters_from_robot",
    "link_blocks",
    "link_from_block",
    "robot_from_parameters",
]

N = N_JOINTS
N_LINK_PARAMS = 10
#: Parameter names in the order of pi (link/joint index 1..5 appended).
PARAMETER_NAMES = tuple(
    [f"{p}{i + 1}" for i in range(N)
     for p in ("m", "mx", "my", "mz", "XX", "XY", "YY", "XZ", "YZ", "ZZ")]
    + [f"fv{j + 1}" for j in range(N)] + [f"fc{j + 1}" for j in range(N)])
N_PARAMS = len(PARAMETER_NAMES)
#: Unit of each entry of pi.
PARAMETER_UNITS = (("kg",) + ("kg·m",) * 3 + ("kg·m²",) * 6) * N + ("N·m·s/rad",) * N \
    + ("N·m",) * N

# (xx, xy, yy, xz, yz, zz) -> tensor entries
_IOTA_INDEX = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))


def _skew(v):
    """[v]x for every vector of v (shape (..., 3)) -> (..., 3, 3)."""
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _inertia_map(v):
    """L(v) with ``I v = L(v) iota``, iota = (xx, xy, yy, xz, yz, zz): (..., 3) -> (..., 3, 6)."""
    L = np.zeros(v.shape + (6,))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    L[..., 0, 0], L[..., 0, 1], L[..., 0, 3] = x, y, z
    L[..., 1, 1], L[..., 1, 2], L[..., 1, 4] = x, y, z
    L[..., 2, 3], L[..., 2, 4], L[..., 2, 5] = x, y, z
    return L


def _stack_frames(robot, q):
    """Link rotations (K, 5, 3, 3) and origins (K, 5, 3) in F of K samples.

    The modified-DH chain ``R_x(alpha_j) T_x(a_j) R_z(q_j) T_z(S_j)`` (paper eq. 2) composed
    for all samples at once (the per-sample :func:`rvm1.kinematics.frames` cost a Python
    call per sample; ``tests/test_regressor.py`` checks ``Y pi`` against
    :func:`rvm1.dynamics.inverse_dynamics`, which uses them, and against Pinocchio).
    """
    K = len(q)
    a = (0.0, 0.0, robot.a23, robot.a34, 0.0)
    S = (0.0, 0.0, 0.0, 0.0, robot.S5)
    R = np.empty((K, N, 3, 3))
    o = np.empty((K, N, 3))
    c, s = np.cos(q), np.sin(q)
    R_prev, o_prev = np.broadcast_to(np.eye(3), (K, 3, 3)), np.zeros((K, 3))
    for j in range(N):
        ca, sa = np.cos(ALPHA[j]), np.sin(ALPHA[j])
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
        Rz = np.zeros((K, 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c[:, j], -s[:, j], s[:, j], c[:, j]
        Rz[:, 2, 2] = 1.0
        base = R_prev @ Rx
        o_prev = o_prev + base[:, :, 0] * a[j]
        R_prev = base @ Rz
        o_prev = o_prev + R_prev[:, :, 2] * S[j]
        R[:, j], o[:, j] = R_prev, o_prev
    return R, o


def _as_samples(x, name):
    x = np.asarray(x, dtype=float)
    single = x.ndim == 1
    x = np.atleast_2d(x)
    if x.ndim != 2 or x.shape[1] != N:
        raise ValueError(f"{name}: expected shape (5,) or (K, 5), got {np.shape(x)}")
    return x, single


def regressor(robot: Robot, q, qd, qdd, coulomb_velocity: float | None = None) -> np.ndarray:
    """The joint-torque regressor Y with ``tau = Y pi``.

    Parameters
    ----------
    robot : Robot
        Supplies the geometry (a23, a34, S5) and gravity only; its inertias are unused.
    q, qd, qdd : array_like, shape (5,) or (K, 5)
        Joint angles [rad], velocities [rad/s], accelerations [rad/s²] of K samples.
    coulomb_velocity : float, optional
        Velocity scale v_c of the Coulomb term [rad/s]; default ``robot.coulomb_velocity``.

    Returns
    -------
    ndarray, shape (5, 60) for one sample or (K, 5, 60)
        Columns in the order of :data:`PARAMETER_NAMES`.
    """
    q, single = _as_samples(q, "q")
    qd, _ = _as_samples(qd, "qd")
    qdd, _ = _as_samples(qdd, "qdd")
    if not (q.shape == qd.shape == qdd.shape):
        raise ValueError(f"q, qd, qdd: expected equal shapes, got {q.shape}, {qd.shape}, {qdd.shape}")
    v_c = robot.coulomb_velocity if coulomb_velocity is None else float(coulomb_velocity)
    K = len(q)
    R, o = _stack_frames(robot, q)
    z = R[..., 2]                                           # (K, 5, 3) joint axes in F
    w = z * qd[..., None]
    omega = np.cumsum(w, axis=1)
    omega_prev = omega - w
    dalpha = np.cross(omega_prev, w) + z * qdd[..., None]
    alpha = np.cumsum(dalpha, axis=1)
    alpha_prev = alpha - dalpha
    d = o.copy()
    d[:, 1:] -= o[:, :-1]                                   # o_i - o_{i-1}, rigid in link i-1
    a_o = np.cumsum(np.cross(alpha_prev, d) + np.cross(omega_prev, np.cross(omega_prev, d)),
                    axis=1) - robot.gravity
    # into each link's own axes
    Rt = np.swapaxes(R, -1, -2)
    wl, al, ao = (np.einsum("kiab,kib->kia", Rt, v) for v in (omega, alpha, a_o))
    Sw, Sa = _skew(wl), _skew(al)
    Fl = np.zeros((K, N, 3, N_LINK_PARAMS))                  # force = Fl @ pi_i
    Fl[..., 0] = ao
    Fl[..., 1:4] = Sa + Sw @ Sw
    Nl = np.zeros((K, N, 3, N_LINK_PARAMS))                  # moment about o_i = Nl @ pi_i
    Nl[..., 1:4] = -_skew(ao)
    Nl[..., 4:] = _inertia_map(al) + Sw @ _inertia_map(wl)
    Fw, Nw = R @ Fl, R @ Nl                                 # into F
    # joint j, link i >= j: z_j . n_i + (z_j x (o_i - o_j)) . f_i
    lever = np.cross(z[:, :, None, :], o[:, None, :, :] - o[:, :, None, :])   # (K, j, i, 3)
    Yl = (np.einsum("kja,kiap->kjip", z, Nw)
          + np.einsum("kjia,kiap->kjip", lever, Fw))
    Yl *= np.triu(np.ones((N, N)))[None, :, :, None]         # only links i >= j
    Y = np.zeros((K, N, N_PARAMS))
    Y[:, :, :N * N_LINK_PARAMS] = Yl.reshape(K, N, N * N_LINK_PARAMS)
    joints = np.arange(N)
    Y[:, joints, N * N_LINK_PARAMS + joints] = qd
    Y[:, joints, N * N_LINK_PARAMS + N + joints] = np.tanh(qd / v_c)
    return Y[0] if single else Y


def parameters_from_robot(robot: Robot) -> np.ndarray:
    """pi of a parameter set, shape (60,), payload merged into link 5 (see module doc)."""
    pi = np.empty(N_PARAMS)
    for i, (m, c, Ic) in enumerate(zip(robot.mass_eff, robot.com_eff, robot.inertia_eff)):
        I_o = Ic + m * (c @ c * np.eye(3) - np.outer(c, c))       # parallel axes to o_i
        block = pi[N_LINK_PARAMS * i:N_LINK_PARAMS * (i + 1)]
        block[0], block[1:4] = m, m * c
        block[4:] = [I_o[a, b] for a, b in _IOTA_INDEX]
    pi[N * N_LINK_PARAMS:N * N_LINK_PARAMS + N] = robot.viscous
    pi[N * N_LINK_PARAMS + N:] = robot.coulomb
    return pi


def link_from_block(block) -> tuple:
    """(m [kg], c [m], centroidal tensor in the link axes [kg·m²]) of one link's 10 values."""
    m = block[0]
    c = np.asarray(block[1:4], dtype=float) / m
    I_o = np.zeros((3, 3))
    for value, (a, b) in zip(block[4:], _IOTA_INDEX):
        I_o[a, b] = I_o[b, a] = value
    return m, c, I_o - m * (c @ c * np.eye(3) - np.outer(c, c))


def link_blocks(pi) -> tuple:
    """Per link :func:`link_from_block` of pi (60,)."""
    pi = np.asarray(pi, dtype=float)
    return tuple(link_from_block(pi[N_LINK_PARAMS * i:N_LINK_PARAMS * (i + 1)]) for i in range(N))


def robot_from_parameters(pi, template: Robot, name: str = "identified",
                          provenance: str = "user", description: str = "") -> Robot:
    """A parameter set with the inertial and friction values of ``pi`` (60,).

    Geometry, gravity and the Coulomb velocity scale come from ``template``; the payload
    is zero (pi's hand includes any payload). Every link and friction value is tagged
    ``provenance``. Raises :class:`~rvm1.parameters.ParameterError` if the values are not
    physically valid (a mass <= 0, a tensor not positive definite ...).
    """
    pi = np.asarray(pi, dtype=float)
    if pi.shape != (N_PARAMS,):
        raise ValueError(f"pi: expected shape ({N_PARAMS},), got {pi.shape}")
    tags = {key: provenance for key in ("mass", "com") + tuple(
        f"inertia.{k}" for k in ("xx", "yy", "zz", "xy", "xz", "yz"))}
    links = tuple(Link(name_, float(m), c, 0.5 * (Ic + Ic.T), dict(tags))
                  for name_, (m, c, Ic) in zip(LINK_NAMES, link_blocks(pi)))
    prov = dict(template.provenance)
    prov.update({"friction.viscous": provenance, "friction.coulomb": provenance})
    robot = Robot(
        name=name, a23=template.a23, a34=template.a34, S5=template.S5, p_z=template.p_z,
        links=links, gravity=np.array(template.gravity, dtype=float),
        viscous=pi[N * N_LINK_PARAMS:N * N_LINK_PARAMS + N].copy(),
        coulomb=pi[N * N_LINK_PARAMS + N:].copy(),
        coulomb_velocity=template.coulomb_velocity, payload=0.0,
        source=f"<{name}>", description=description, provenance=prov)
    validate(robot)
    return robot
