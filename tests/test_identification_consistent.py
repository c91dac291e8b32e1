"""The consistent fit reaches the optimum of its own objective, checked without the solver
(on a noisy recording of the cad arm, where the constraints act):
the written links are physical (pseudo-inertia from mass, CoM and centroidal inertia, not
from the solver's map), and no feasible direction lowers the objective (for a convex
problem, a certificate of the global optimum)."""

import numpy as np
import pytest

from rvm1.identification_consistent import GAP, MARGIN, solve
from rvm1.parameters import load
from rvm1.regressor import link_from_block, parameters_from_robot

N = 5


def pseudo_inertia_from_physics(block):
    """J = integral of [r; 1][r; 1]ᵀ dm, from m, c and the centroidal tensor."""
    m, c, Ic = link_from_block(block)
    Sigma_c = 0.5 * np.trace(Ic) * np.eye(3) - Ic            # centroidal second moments
    J = np.zeros((4, 4))
    J[:3, :3] = Sigma_c + m * np.outer(c, c)
    J[:3, 3] = J[3, :3] = m * c
    J[3, 3] = m
    return J


def point_masses(rng, k=6):
    """10 parameters of a random cloud of point masses (always physical)."""
    m = rng.uniform(0.05, 0.5, k)
    p = rng.normal(0, 0.1, (k, 3))
    I = sum(mi * (pi @ pi * np.eye(3) - np.outer(pi, pi)) for mi, pi in zip(m, p))
    h = m @ p
    return np.array([m.sum(), *h, I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])


@pytest.fixture(scope="module")
def problem():
    """The fit of a noisy recording of the cad arm (no friction: the friction bounds act)
    with the solid set as prior: its data term D, d, prior weights w and the solution."""
    from pathlib import Path
    from rvm1 import dynamics as dyn
    from rvm1.base_parameters import base_parameters
    from rvm1.excitation import FourierTrajectory
    from rvm1.identification import _prior_scale, estimate_base, stack
    from rvm1.identification_data import JointData, filtered
    from rvm1.scenarios.config import load_scenario
    import scipy.linalg
    excite = Path(__file__).resolve().parents[1] / "scenarios" / "excite.toml"
    traj = FourierTrajectory.from_table(load_scenario(excite).runs[0].fourier)
    cad, solid = load("cad"), load("solid")
    t = np.arange(0, traj.period, 2e-3)
    q, qd, qdd = traj.evaluate(t)
    tau = np.array([dyn.inverse_dynamics(cad, *s) for s in zip(q, qd, qdd)])
    tau += np.random.default_rng(4).normal(0, 0.05, tau.shape)
    base = base_parameters(solid)
    W, y = stack(solid, base, filtered(JointData(t, q, tau), 0.05, 3))
    est = estimate_base(W, y, "wls", 25)
    info = np.linalg.pinv(est.cov)
    R = scipy.linalg.cholesky(0.5 * (info + info.T))
    prior = parameters_from_robot(solid)
    return R @ base.K, R @ est.value, 1e-3 / _prior_scale(prior), prior


def objective(D, d, w, prior, x):
    return float(np.sum((D @ x - d) ** 2) + np.sum((w * (x - prior)) ** 2))


@pytest.mark.slow
def test_the_solution_is_physical_with_the_margin(problem):
    D, d, w, prior = problem
    sol = solve(D, d, w, prior)
    assert sol.ok, sol.status
    for i in range(N):
        sl = slice(10 * i, 10 * (i + 1))
        J, J0 = pseudo_inertia_from_physics(sol.pi[sl]), pseudo_inertia_from_physics(prior[sl])
        # J - eps J0 positive semidefinite (to rounding)
        L = np.linalg.cholesky(J0)
        Li = np.linalg.inv(L)
        assert np.linalg.eigvalsh(Li @ J @ Li.T)[0] >= MARGIN * (1 - 1e-6)
    assert np.all(sol.pi[50:] >= 0)


@pytest.mark.slow
def test_no_feasible_direction_lowers_the_objective(problem):
    D, d, w, prior = problem
    sol = solve(D, d, w, prior)
    f0 = objective(D, d, w, prior, sol.pi)
    assert abs(f0 - sol.objective) <= 1e-9 * f0
    rng = np.random.default_rng(0)
    directions = [prior - sol.pi]                      # towards the prior (feasible)
    for _ in range(40):                                # adding mass anywhere keeps J ⪰ eps J0
        dvec = np.zeros(60)
        i = rng.integers(N)
        dvec[10 * i:10 * (i + 1)] = point_masses(rng)
        directions.append(dvec)
    for k in range(50, 60):                            # more friction
        dvec = np.zeros(60)
        dvec[k] = 1.0
        directions.append(dvec)
    worst = 0.0
    for dvec in directions:
        for alpha in np.geomspace(1e-8, 1, 17):
            worst = min(worst, objective(D, d, w, prior, sol.pi + alpha * dvec) - f0)
    # no feasible point found lower than the certified gap allows
    assert worst >= -(GAP + 1e-9 * f0), worst
    # the constraints act: the unconstrained optimum is not physical (negative friction)
    free = np.linalg.lstsq(np.vstack([D, np.diag(w)]), np.concatenate([d, w * prior]),
                           rcond=None)[0]
    assert np.any(free[50:] < 0) and objective(D, d, w, prior, free) < f0


def test_a_consistent_interior_optimum_is_returned_exactly():
    prior = parameters_from_robot(load("solid"))
    truth = parameters_from_robot(load("cad"))
    truth[50:] = 0.1
    D = np.random.default_rng(1).normal(size=(60, 60))
    sol = solve(D, D @ truth, np.full(60, 1e-9), prior)
    assert sol.ok and sol.gap == 0
    np.testing.assert_allclose(sol.pi, truth, rtol=1e-6, atol=1e-9)
