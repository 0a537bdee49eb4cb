"""The distance parts of the Lipschitz tube (controllers/distance.py): each form of a bound is the same bound."""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from rkmpc_bench.controllers.distance import DISTANCES


@pytest.mark.parametrize("norm", sorted(DISTANCES))
def test_least_is_the_smallest_s_the_constraints_admit_and_bounds_the_two_norm(norm):
    rng = np.random.default_rng(0)
    part = DISTANCES[norm]()
    k, T = 5, 4
    D = rng.normal(size=(k, T))
    s = cp.Variable(T)
    cons, _ = part.constraints(cp.Constant(D), s)
    cp.Problem(cp.Minimize(cp.sum(s)), cons).solve(solver="CLARABEL")
    least = part.least(D)
    np.testing.assert_allclose(s.value, least, rtol=1e-6, atol=1e-7)
    assert np.all(least >= np.linalg.norm(D, axis=0) * (1 - 1e-12))


@pytest.mark.parametrize("norm", sorted(DISTANCES))
def test_numeric_rows_are_the_cvxpy_constraints(norm):
    """min sum(s) over u fixed: the rows and cones of numeric_rows give the same least s as the CVXPY form."""
    rng = np.random.default_rng(1)
    part = DISTANCES[norm]()
    T, k, nu = 3, 4, 2
    Mz, c = rng.normal(size=(T, k, nu)), rng.normal(size=(T, k))
    u = rng.normal(size=nu)
    layout, n = {"u": (0, nu), "s": (nu, nu + T)}, nu + T
    for name, size, _ in part.numeric_vars(k, T):
        layout[name] = (n, n + size)
        n += size
    lin, cones = part.numeric_rows(Mz, c, layout, n)
    x = cp.Variable(n)
    cons = [x[:nu] == u]
    cons += [G @ x <= h for G, h in lin]
    cons += [cp.SOC(h[0] - G[0] @ x, h[1:] - G[1:] @ x) for G, h in cones]
    i, j = layout["s"]
    cp.Problem(cp.Minimize(cp.sum(x[i:j])), cons).solve(solver="CLARABEL")
    D = (Mz @ u + c).T                                   # columns d_j = Mz_j u + c_j
    np.testing.assert_allclose(x.value[i:j], part.least(D), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("norm", sorted(DISTANCES))
def test_terminal_bound_is_at_least_the_two_norm_and_tight_at_its_least(norm):
    rng = np.random.default_rng(2)
    part = DISTANCES[norm]()
    v = rng.normal(size=6)
    expr, cons, _ = part.terminal(cp.Constant(v))
    prob = cp.Problem(cp.Minimize(expr), cons)
    prob.solve(solver="CLARABEL")
    expected = {"l2": np.linalg.norm(v), "l1": np.abs(v).sum(), "linf": np.sqrt(v.size) * np.abs(v).max()}[norm]
    assert prob.value == pytest.approx(expected, rel=1e-6)
    assert prob.value >= np.linalg.norm(v) * (1 - 1e-9)
