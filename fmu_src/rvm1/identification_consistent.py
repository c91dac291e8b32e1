"""The physically consistent full parameter set: a convex program solved to optimality.

Each link's 10 parameters ``(m, h = m c, I_o)`` (inertia about the frame origin) map
linearly onto its pseudo-inertia (Wensing, Kim & Slotine 2017)::

    J = [[Sigma, h], [hᵀ, m]],   Sigma = tr(I_o)/2 · 1 - I_o

and the link is physically consistent (a positive mass whose density gives this inertia)
exactly when ``J`` is positive definite. The fit is the semidefinite program

    minimise   |D pi - d|² + |w (pi - pi_prior)|²
    subject to J_i(pi) - eps J_i(pi_prior) ⪰ 0   (i = 1..5),   friction >= 0,
               tr J_i(pi) <= BOUND tr J_i(pi_prior),   friction <= BOUND x its scale

with ``D``, ``d`` the base estimate's information (:func:`rvm1.identification.consistent_parameters`)
and ``w`` a weak pull towards the prior. The margin ``eps`` J_prior keeps every link
off the boundary in units that fit the link (a fraction of the prior's own mass
distribution in every direction), so no mass, principal moment or triangle inequality
of the written set is zero to rounding. The upper bounds keep the feasible set bounded
(without them the barrier's early steps run off towards infinite mass); a solution on them
is reported as such, not as optimal.

Solved by a primal barrier (interior-point) method (Boyd & Vandenberghe 2004, §11.3):
Newton steps on ``t |D pi - d|² + t |w (pi - pi_prior)|² - sum log(slacks)`` with a
feasibility-keeping backtracking line search, ``t`` multiplied by :data:`T_FACTOR` after
each centring. The stop is a certificate, not an iteration count: the barrier's
multipliers (``G_i⁻¹ / t`` and ``1 / (t slack)``) are dual feasible at any strictly
feasible point, and the objective minus their Lagrange dual value bounds the distance
from the global optimum (weak duality; the problem is convex). ``optimal`` means that
bound is below ``gap`` (:data:`GAP` plus :data:`REL_GAP` of the objective); anything else
is reported with the reason. Newton systems are solved through a QR factor of the stacked
square roots of the Hessian, in coordinates where the objective is well conditioned
(:func:`_coordinates`). Where the unconstrained minimum is already strictly feasible it
is returned as it is (it is then the optimum, gap 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import N_JOINTS
import scipy.linalg

__all__ = ["SolveResult", "pseudo_inertia", "solve", "MARGIN", "GAP"]

N = N_JOINTS
N_LINK = 10
N_FRICTION = 2 * N
#: Fraction of the prior's pseudo-inertia every link keeps in every direction.
MARGIN = 1e-3
#: Default absolute duality gap at which the solve stops (objective units: the
#: information-weighted misfit is a chi²: 1e-3 is a few hundredths of a standard deviation).
GAP = 1e-3
#: ... plus this fraction of the objective (rounding of large residuals).
REL_GAP = 1e-9
#: Barrier parameter growth per centring.
T_FACTOR = 20.0
_MAX_NEWTON = 100
#: Newton decrement (squared, halved) at which a centring stops.
_CENTRED = 1e-6
#: Plausibility bounds that keep the feasible set bounded: tr J_i <= BOUND tr J_prior,i
#: (no link a hundred times the prior's size or mass) and friction <= BOUND x its scale.
BOUND = 100.0
#: Friction scale of the bound where the prior has none [N·m·s/rad, N·m].
FRICTION_SCALE = 1.0
_BARRIERS = 4 * N + N + 2 * N_FRICTION


def _basis():
    """E (10, 4, 4): J of a link = sum_a pi_a E_a (``rvm1.regressor`` block order)."""
    E = np.zeros((N_LINK, 4, 4))
    E[0, 3, 3] = 1.0
    for k in range(3):
        E[1 + k, k, 3] = E[1 + k, 3, k] = 1.0
    # iota order XX XY YY XZ YZ ZZ; Sigma = tr(I)/2 - I
    iota = [(0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2)]
    for a, (r, c) in enumerate(iota):
        I = np.zeros((3, 3))
        I[r, c] = I[c, r] = 1.0
        E[4 + a, :3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    return E


_E = _basis()
_TRACE_E = np.trace(_E, axis1=1, axis2=2)


def pseudo_inertia(block) -> np.ndarray:
    """The 4x4 pseudo-inertia of one link's 10 parameters (module doc)."""
    return np.tensordot(np.asarray(block, dtype=float), _E, axes=1)


@dataclass
class SolveResult:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    pi : ndarray, shape (60,)
    status : str
        ``"optimal"`` (duality gap certified below the tolerance) or the reason it is not.
    objective, gap : float
        The objective at ``pi`` and the certified bound on its distance from the optimum.
    newton_steps : int
    margin : ndarray, shape (5,)
        Smallest eigenvalue of ``J_prior^-1/2 J J_prior^-1/2`` per link (>= eps).
    """

    pi: np.ndarray
    status: str
    objective: float
    gap: float
    newton_steps: int
    margin: np.ndarray

    @property
    def ok(self) -> bool:
        """Whether the solve certified optimality."""
        return self.status == "optimal"


def _generalised_margin(pi, pi_prior):
    out = np.empty(N)
    for i in range(N):
        sl = slice(N_LINK * i, N_LINK * (i + 1))
        out[i] = scipy.linalg.eigh(pseudo_inertia(pi[sl]), pseudo_inertia(pi_prior[sl]),
                                   eigvals_only=True)[0]
    return out


def _coordinates(D, w):
    """T (60, 60) with pi = T z making the objective's matrix well conditioned, and T⁻¹.

    ``D`` (the data term) is rank-deficient and its scale can exceed the prior term's
    ``w`` by 1e16 (noise-free data), beyond double precision if the two are stacked as
    they are. Split pi into D's row space, scaled by its singular values
    (``z1 -> V1 S⁻¹ z1``: the data term becomes ``|U z1 - d|²``), and its null space,
    scaled so that the prior term is orthonormal there.
    """
    U, S, Vt = np.linalg.svd(D, full_matrices=True)
    rank = int(np.sum(S > S[0] * 1e-13))
    V1, V0 = Vt[:rank].T, Vt[rank:].T
    n = D.shape[1]
    T, T_inv = np.zeros((n, n)), np.zeros((n, n))
    T[:, :rank], T_inv[:rank] = V1 / S[:rank], S[:rank, None] * V1.T
    if V0.shape[1]:
        R0 = np.linalg.qr(w[:, None] * V0, mode="r")
        T[:, rank:] = scipy.linalg.solve_triangular(R0.T, V0.T, lower=True).T
        T_inv[rank:] = R0 @ V0.T
    return T, T_inv


def solve(D, d, w, pi_prior, eps: float = MARGIN, gap: float = GAP) -> SolveResult:
    """Minimise ``|D pi - d|² + |w (pi - pi_prior)|²`` over consistent sets (module doc).

    Parameters
    ----------
    D : ndarray, shape (M, 60)
        Data term (may be rank-deficient).
    d : ndarray, shape (M,)
    w : ndarray, shape (60,)
        Prior weights (> 0).
    pi_prior : ndarray, shape (60,)
        A consistent set (every J positive definite): the prior, the margin's reference and
        the start.
    eps : float
        The margin (module doc), 0 <= eps < 1.
    gap : float
        Duality gap to reach [objective units], plus :data:`REL_GAP` of the objective.
    """
    D, d, w, pi_prior = (np.asarray(x, dtype=float) for x in (D, d, w, pi_prior))
    J_prior = [pseudo_inertia(pi_prior[N_LINK * i:N_LINK * (i + 1)]) for i in range(N)]
    for i, J in enumerate(J_prior):
        if np.linalg.eigvalsh(J)[0] <= 0:
            raise ValueError(f"prior link {i + 1}: pseudo-inertia not positive definite")
    floor = [eps * J for J in J_prior]
    n_in = N * N_LINK
    T, T_inv = _coordinates(D, w)
    Az = np.vstack([D @ T, w[:, None] * T])             # the objective in z: |Az z - bz|²
    bz = np.concatenate([d, w * pi_prior])

    trace_max = np.array([BOUND * np.trace(J) for J in J_prior])
    friction_max = BOUND * np.maximum(np.abs(pi_prior[n_in:]), FRICTION_SCALE)

    def slack(x):
        """G_i (4x4); None where x is not strictly feasible."""
        fr = x[n_in:]
        if np.any(fr <= 0) or np.any(fr >= friction_max):
            return None
        G = []
        for i in range(N):
            Gi = pseudo_inertia(x[N_LINK * i:N_LINK * (i + 1)]) - floor[i]
            if np.trace(Gi) >= trace_max[i] - np.trace(floor[i]):
                return None
            try:
                np.linalg.cholesky(Gi)
            except np.linalg.LinAlgError:
                return None
            G.append(Gi)
        return G

    def upper(G):
        """Slack of the bounds on tr J_i (5,)."""
        return np.array([trace_max[i] - np.trace(floor[i]) - np.trace(G[i]) for i in range(N)])

    # the iterate is u = z - z_free: near the optimum the residual is small against bz,
    # and Az z - bz would lose it to cancellation
    z_free = np.linalg.lstsq(Az, bz, rcond=None)[0]
    x_free, r_free = T @ z_free, Az @ z_free - bz

    def residual(u):
        return Az @ u + r_free

    def logs(x, G):
        fr = x[n_in:]
        return (sum(np.linalg.slogdet(Gi)[1] for Gi in G) + float(np.sum(np.log(fr)))
                + float(np.sum(np.log(friction_max - fr))) + float(np.sum(np.log(upper(G)))))

    def result(u, status, gap_, steps):
        x = x_free + T @ u
        r = residual(u)
        return SolveResult(x, status, float(r @ r), gap_, steps, _generalised_margin(x, pi_prior))

    Rz = np.linalg.qr(Az, mode="r")

    def certificate(z, x, G, t):
        """Objective minus the Lagrange dual value of the barrier's multipliers at x.

        The multipliers (Z_i = G_i⁻¹ / t, 1 / (t slack) for the scalar bounds) are dual
        feasible at any strictly feasible x, so this bounds the distance from the optimum
        whether or not x is exactly centred (weak duality).
        """
        # L(x) = f(x) - sum_k lambda_k h_k(x), the h_k affine: min over x of L is, about
        # the current point, f - sum lambda h - |Rz⁻ᵀ v|² / 4 with v = -dL/dz there, so
        # the gap is sum lambda h + |Rz⁻ᵀ v|² / 4 (no large terms to cancel)
        c = np.zeros(len(x))
        g = upper(G)
        complementary = 0.0
        for i in range(N):
            sl = slice(N_LINK * i, N_LINK * (i + 1))
            Z = np.linalg.inv(G[i]) / t
            c[sl] = np.einsum("ij,aji->a", Z, _E) - _TRACE_E / (t * g[i])
            complementary += float(np.sum(Z * G[i])) + 1 / t
        fr = x[n_in:]
        h = friction_max - fr
        c[n_in:] = 1 / (t * fr) - 1 / (t * h)
        complementary += 2 * len(fr) / t
        v = T.T @ c - 2 * Az.T @ residual(z)
        y = scipy.linalg.solve_triangular(Rz, v, trans="T")
        return complementary + 0.25 * float(y @ y)

    # where the unconstrained optimum is strictly feasible it is the optimum
    if slack(x_free) is not None:
        return result(np.zeros(len(z_free)), "optimal", 0.0, 0)

    # a strictly interior start: the prior's links, its friction lifted off zero
    x = pi_prior.copy()
    x[n_in:] = np.maximum(pi_prior[n_in:], 0.0) + 0.1 * np.maximum(np.abs(pi_prior[n_in:]), 1e-2)
    z = T_inv @ (x - x_free)
    x = x_free + T @ z
    G = slack(x)
    r = residual(z)
    t = _BARRIERS / max(float(r @ r), 1e-300)
    steps = 0
    status = "optimal"
    best, certified = None, np.inf

    def tolerance(z):
        r = residual(z)
        return gap + REL_GAP * float(r @ r)

    while True:
        for _ in range(_MAX_NEWTON):
            r = residual(z)
            grad_x = np.zeros(len(x))
            roots = []
            for i in range(N):
                sl = slice(N_LINK * i, N_LINK * (i + 1))
                L = np.linalg.cholesky(G[i])
                Linv = scipy.linalg.solve_triangular(L, np.eye(4), lower=True)
                grad_x[sl] -= np.einsum("ij,aji->a", Linv.T @ Linv, _E)
                # Hessian of -log det G: tr(G⁻¹ E_a G⁻¹ E_b) = vec(C_a)·vec(C_b) with
                # C_a = L⁻¹ E_a L⁻ᵀ (G = L Lᵀ): a square root without forming the Hessian
                C = (Linv @ _E @ Linv.T).reshape(N_LINK, 16)
                roots.append(C.T @ T[sl])
            # -log(c - tr J): gradient tr(E_a) / g, Hessian tr(E_a) tr(E_b) / g²
            g = upper(G)
            for i in range(N):
                sl = slice(N_LINK * i, N_LINK * (i + 1))
                grad_x[sl] += _TRACE_E / g[i]
                roots.append((_TRACE_E / g[i])[None, :] @ T[sl])
            fr = x[n_in:]
            h = friction_max - fr
            grad_x[n_in:] += 1 / h - 1 / fr
            roots.append(T[n_in:] / fr[:, None])
            roots.append(T[n_in:] / h[:, None])
            grad = 2 * t * (Az.T @ r) + T.T @ grad_x
            M = np.vstack([np.sqrt(2 * t) * Az] + roots)
            scale = np.linalg.norm(M, axis=0)              # column equilibration
            R = scipy.linalg.qr(M / scale, mode="r")[0][:len(z)]
            dz = -scipy.linalg.solve_triangular(
                R, scipy.linalg.solve_triangular(R, grad / scale, trans="T")) / scale
            decrement = float(-grad @ dz)                   # Newton decrement squared
            steps += 1
            # the certificate below judges the point; this only ends the Newton steps
            centred = _CENTRED
            if decrement / 2 <= centred:
                break
            # the merit's change from its parts: t |r|² itself is too large to difference
            Adz, log0 = Az @ dz, logs(x, G)
            s = 1.0
            while s >= 1e-20:
                xn = x_free + T @ (z + s * dz)
                Gn = slack(xn)
                if Gn is not None and (t * float((s * Adz) @ (2 * r + s * Adz))
                                       - (logs(xn, Gn) - log0)) <= -0.25 * s * decrement:
                    break
                s *= 0.5
            if s < 1e-20:
                if decrement / 2 <= 100 * centred:     # centred to rounding
                    break
                status = "line search failed (numerical precision of the Newton system)"
                break
            z, x, G = z + s * dz, xn, Gn
        else:
            status = f"centring did not converge in {_MAX_NEWTON} Newton steps"
        if status != "optimal":
            if best is not None:            # a late centring lost to rounding
                z, x, G, certified = best
                status = "optimal" if certified <= tolerance(z) else (
                    f"{status}; duality gap {certified:.3g} at the last centred point")
            break
        if _BARRIERS / t <= gap:
            certified = certificate(z, x, G, t)
            best = (z, x, G, certified)
            if certified <= tolerance(z):
                break
        t *= T_FACTOR
    if status == "optimal":
        near = [f"link {i + 1}" for i, g in enumerate(upper(G)) if g < 0.01 * trace_max[i]]
        near += [f"friction {k + 1}" for k in np.flatnonzero(x[n_in:] > 0.99 * friction_max)]
        if near:
            status = (f"at the plausibility bound (BOUND = {BOUND:g} x the prior) for "
                      + ", ".join(near))
    return result(z, status, certified, steps)
