"""Robustly invariant terminal ellipsoid (controllers/terminal.py): LMI, P-form re-check, sampling, closed loop."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize

import rkmpc_bench  # noqa: F401
from rkmpc_bench.controllers.rkmpc_paper import condition_14
from rkmpc_bench.controllers.terminal import (
    TerminalEllipsoid,
    recheck_ellipsoid,
    robust_invariant_ellipsoid,
)
from rkmpc_bench.koopman import HankelLifting
from rkmpc_bench import box_polytope

from _helpers_terminal import check_invariance_samples, hankel_shift_norm_bound, worst_case_error

REL = 1e-7      # invariance tolerance of the sampling checks (relative to the level 1)


# ----------------------------------------------------------------------------
# examples
# ----------------------------------------------------------------------------
def _hankel_example():
    """n = 2, m = 1, d_x = d_u = 1 (N = 5): random data rows and the exact shift rows."""
    lift = HankelLifting(n=2, m=1, d_x=1, d_u=1)
    rng = np.random.default_rng(0)
    N = lift.N
    A_data = 0.15 * rng.standard_normal((2, N))
    A_data[:, :2] += np.array([[0.9, 0.1], [-0.1, 0.85]])
    B_data = np.array([[0.0], [0.5]]) + 0.05 * rng.standard_normal((2, 1))
    A_fixed, B_fixed = lift.shift_matrices()
    A, B = np.vstack([A_data, A_fixed]), np.vstack([B_data, B_fixed])
    x_st, u_st = np.array([0.2, -0.1]), np.array([0.1])
    psi_st = lift.equilibrium(x_st, u_st)
    eps_st = x_st - A_data @ psi_st - B_data @ u_st          # offset-free estimate: a true steady state
    Ps, qs = box_polytope([-1.0, -1.0], [1.0, 1.0])
    H, g = box_polytope([-1.0], [1.0])
    return dict(A=A, B=B, E=lift.E, C=lift.C, Ps=Ps, qs=qs, H=H, g=g, x_st=x_st, u_st=u_st,
                psi_st=psi_st, eps_st=eps_st, lift=lift)


def _solve(ex, L, **kw) -> TerminalEllipsoid:
    return robust_invariant_ellipsoid(ex["A"], ex["B"], ex["E"], L, ex["Ps"], ex["qs"], ex["H"], ex["g"],
                                      ex["C"], ex["x_st"], ex["u_st"], **kw)


@pytest.fixture(scope="module")
def hankel():
    ex = _hankel_example()
    ells = {L: _solve(ex, L) for L in (1e-3, 1e-2)}
    for L, ell in ells.items():
        print(f"\n[terminal] Hankel N=5, L={L:g}: feasible={ell.feasible}, {ell.solve_time_s:.3f} s, "
              f"{ell.info['n_sdp']} SDPs, tau={ell.tau:.4g}, status={ell.status}")
    return ex, ells


def _sample_omega(ell, n, rng, boundary_fraction=0.5):
    """Points z = P^{-1/2} v, v uniform in the unit ball / on the unit sphere."""
    N = ell.P.shape[0]
    V = rng.standard_normal((n, N))
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    n_int = int(round(n * (1 - boundary_fraction)))
    V[:n_int] *= rng.uniform(size=(n_int, 1)) ** (1.0 / N)
    return V @ np.linalg.inv(ell.sqrt_P())


# ----------------------------------------------------------------------------
# 1. Hankel example: LMI feasible, re-check passes, Prop. 2 (14) impossible
# ----------------------------------------------------------------------------
def test_hankel_example_is_a_true_steady_state():
    ex = _hankel_example()
    psi_next = ex["A"] @ ex["psi_st"] + ex["B"] @ ex["u_st"] + ex["E"] @ ex["eps_st"]
    np.testing.assert_allclose(psi_next, ex["psi_st"], atol=1e-14)


@pytest.mark.parametrize("L", [1e-3, 1e-2])
def test_hankel_lmi_feasible_and_rechecked(hankel, L):
    ex, ells = hankel
    ell = ells[L]
    assert ell.feasible, ell.status
    assert ell.P.shape == (5, 5) and ell.K.shape == (1, 5) and ell.tau > 0
    # independent P-form re-check with the caller's data
    chk = recheck_ellipsoid(ell.P, ell.K, ell.tau, ex["A"], ex["B"], ex["E"], L, ex["Ps"], ex["qs"], ex["H"], ex["g"],
                            ex["C"], ex["x_st"], ex["u_st"])
    assert chk["ok"], chk["reason"]
    assert chk["s_max_eig"] <= 0.0                  # strictly: the SDP's margin survives the re-check
    assert np.all(chk["state_slack"] >= 0) and np.all(chk["input_slack"] >= 0)
    assert np.linalg.eigvalsh(ell.P).min() > 0
    # the raw S-procedure matrix (not normalised) is negative semidefinite as well
    A_K = ex["A"] + ex["B"] @ ell.K
    P, E, K, tau = ell.P, ex["E"], ell.K, ell.tau
    S = np.block([[A_K.T @ P @ A_K - P + tau * L ** 2 * (np.eye(5) + K.T @ K), A_K.T @ P @ E],
                  [E.T @ P @ A_K, E.T @ P @ E - tau * np.eye(2)]])
    assert np.linalg.eigvalsh(S).max() <= 1e-12 * np.abs(S).max()


@pytest.mark.parametrize("L", [1e-3, 1e-2])
def test_prop2_condition_14_fails_for_the_same_model(hankel, L):
    ex, ells = hankel
    ell = ells[L]
    A, B = ex["A"], ex["B"]
    # the shift rows copy x_t into the x_{t-1} slot: ||A + BK||_op >= 1 for every K (ERRATA 5)
    assert hankel_shift_norm_bound(A, B) >= 1.0 - 1e-12
    assert np.linalg.norm(A + B @ ell.K, 2) >= 1.0 - 1e-12
    lhs14 = np.linalg.norm(A + B @ ell.K, 2) + L * max(np.linalg.norm(ell.K, 2), 1.0)
    assert lhs14 > 1.0
    # ... and no other K does better: the minimum of (14)'s left side is > 1
    value, _, status = condition_14(A, B, L)
    assert value > 1.0, status


# ----------------------------------------------------------------------------
# 2. invariance by sampling with the worst-case error
# ----------------------------------------------------------------------------
def _fine_search_max(P, E, a, radius, n_angles=20000):
    th = np.linspace(0.0, 2 * np.pi, n_angles, endpoint=False)
    W = radius * np.stack([np.cos(th), np.sin(th)], axis=1)        # nw = 2
    R = a[None, :] + W @ E.T
    return float(np.max(np.einsum("ki,ij,kj->k", R, P, R)))


def test_worst_case_error_is_the_exact_maximiser():
    rng = np.random.default_rng(3)
    N = 5
    for trial in range(30):
        M = rng.standard_normal((N, N))
        P = M @ M.T + 0.1 * np.eye(N)
        E = rng.standard_normal((N, 2))
        a = rng.standard_normal(N) if trial % 5 else np.zeros(N)      # a = 0: the "hard case"
        radius = float(rng.uniform(0.01, 2.0))
        w = worst_case_error(P, E, a, radius)
        assert np.linalg.norm(w) == pytest.approx(radius, rel=1e-9)  # convex objective: boundary
        r = a + E @ w
        f_star = float(r @ P @ r)
        f_grid = _fine_search_max(P, E, a, radius)
        assert f_star >= f_grid * (1 - 1e-12)                       # never beaten by the grid
        assert f_star <= f_grid * (1 + 1e-6)                        # and the grid approaches it
    # n_w = 1: the maximiser is one of +-radius
    P, E, a = np.diag([2.0, 1.0]), np.array([[1.0], [0.5]]), np.array([0.3, -1.0])
    w = worst_case_error(P, E, a, 0.7)
    vals = [float((a + E @ [s]) @ P @ (a + E @ [s])) for s in (0.7, -0.7)]
    assert float((a + E @ w) @ P @ (a + E @ w)) == pytest.approx(max(vals), rel=1e-14)
    assert np.all(worst_case_error(P, E, a, 0.0) == 0)


@pytest.mark.parametrize("L", [1e-3, 1e-2])
def test_sampled_invariance_worst_case(hankel, L):
    ex, ells = hankel
    ell = ells[L]
    rng = np.random.default_rng(11)
    res = check_invariance_samples(ell, ex["A"], ex["B"], ex["E"], L, ex["psi_st"], 2000, rng,
                                   Ps=ex["Ps"], qs=ex["qs"], H=ex["H"], g=ex["g"], C=ex["C"], u_st=ex["u_st"])
    print(f"\n[terminal] sampling, L={L:g}: {res}")
    assert res["ok"], res
    assert res["n_outside"] == 0 and res["max_V_next"] <= 1 + REL
    assert res["max_ratio"] <= 1 + REL
    assert res["max_state_violation"] <= 0 and res["max_input_violation"] <= 0

    # the same, independently: boundary points, worst case by the analytic maximiser and a fine search
    A_K = ex["A"] + ex["B"] @ ell.K
    E, P, K = ex["E"], ell.P, ell.K
    Z = _sample_omega(ell, 200, rng, boundary_fraction=1.0)
    for z in Z:
        assert ell.contains(ex["psi_st"] + z, ex["psi_st"], tol=1e-12)
        radius = L * np.linalg.norm(np.concatenate([z, K @ z]))
        a = A_K @ z
        w = worst_case_error(P, E, a, radius)
        psi_next = ex["psi_st"] + a + E @ w
        assert ell.contains(psi_next, ex["psi_st"], tol=REL)
        assert _fine_search_max(P, E, a, radius, 2000) <= 1 + REL
        # the point and its input satisfy the constraints
        u = ell.feedback(ex["psi_st"] + z, ex["psi_st"], ex["u_st"])
        assert np.all(ex["Ps"] @ (ex["C"] @ (ex["psi_st"] + z)) <= ex["qs"])
        assert np.all(ex["H"] @ u <= ex["g"])


def test_sampled_trajectories_with_adversarial_errors(hankel):
    """Repeat the worst-case step 30 times: the lifted state never leaves Omega."""
    ex, ells = hankel
    L = 1e-2
    ell = ells[L]
    A_K = ex["A"] + ex["B"] @ ell.K
    rng = np.random.default_rng(5)
    for z in _sample_omega(ell, 50, rng, boundary_fraction=1.0):
        v_prev = float(z @ ell.P @ z)
        for _ in range(30):
            w = worst_case_error(ell.P, ex["E"], A_K @ z, L * np.linalg.norm(np.concatenate([z, ell.K @ z])))
            z = A_K @ z + ex["E"] @ w
            v = float(z @ ell.P @ z)
            assert v <= v_prev * (1 + 1e-9) + 1e-15 and v <= 1 + REL
            v_prev = v


# ----------------------------------------------------------------------------
# 3. a true nonlinear system: x+ = A0 x + B0 u + c sin(x)
# ----------------------------------------------------------------------------
A0 = np.array([[1.02, 0.1], [0.05, 0.98]])       # open-loop unstable (eigenvalue 1.07)
B0 = np.array([[0.0], [0.1]])


def _nonlinear_example(c):
    u_st = np.array([0.05])
    with np.errstate(all="ignore"):
        x_st = scipy.optimize.fsolve(lambda x: A0 @ x + B0 @ u_st + c * np.sin(x) - x, np.zeros(2), xtol=1e-13)
    assert np.linalg.norm(A0 @ x_st + B0 @ u_st + c * np.sin(x_st) - x_st) < 1e-12
    Ps, qs = box_polytope([-1.0, -1.0], [1.0, 1.0])
    H, g = box_polytope([-1.0], [1.0])
    return x_st, u_st, Ps, qs, H, g


@pytest.mark.parametrize("c", [0.02, 0.05])
def test_nonlinear_closed_loop_stays_in_omega(c):
    # Koopman model with d_x = d_u = 0: A_data = [A0], B_data = B0, E = I, error eps_x = c sin(x),
    # which is c-Lipschitz in [x; u] (Jacobian c diag(cos x)), so L = c is valid.
    x_st, u_st, Ps, qs, H, g = _nonlinear_example(c)
    ell = robust_invariant_ellipsoid(A0, B0, np.eye(2), c, Ps, qs, H, g, np.eye(2), x_st, u_st)
    print(f"\n[terminal] nonlinear c={c:g}: feasible={ell.feasible}, {ell.solve_time_s:.3f} s, status={ell.status}")
    assert ell.feasible, ell.status
    rng = np.random.default_rng(7)
    X = x_st + _sample_omega(ell, 300, rng, boundary_fraction=0.5)
    worst = 0.0
    for x in X:
        v = ell.value(x, x_st)
        for _ in range(50):
            u = ell.feedback(x, x_st, u_st)
            assert np.all(H @ u <= g) and np.all(Ps @ x <= qs)
            x_next = A0 @ x + B0 @ u + c * np.sin(x)
            # the realised error increment respects the Lipschitz bound used by the LMI
            w = c * (np.sin(x) - np.sin(x_st))
            assert np.linalg.norm(w) <= c * np.linalg.norm(np.concatenate([x - x_st, u - u_st])) * (1 + 1e-12)
            x = x_next
            v_next = ell.value(x, x_st)
            assert v_next <= 1 + REL and v_next <= v * (1 + 1e-9) + 1e-15
            v = v_next
            worst = max(worst, v)
    assert worst <= 1 + REL
    # and the worst case allowed by the bound, by sampling
    res = check_invariance_samples(ell, A0, B0, np.eye(2), c, x_st, 1000, rng,
                                   Ps=Ps, qs=qs, H=H, g=g, C=np.eye(2), u_st=u_st)
    assert res["ok"], res


def test_contraction_rate_is_certified():
    c, rate = 0.02, 0.97
    x_st, u_st, Ps, qs, H, g = _nonlinear_example(c)
    ell = robust_invariant_ellipsoid(A0, B0, np.eye(2), c, Ps, qs, H, g, np.eye(2), x_st, u_st, rate=rate)
    assert ell.feasible, ell.status
    assert ell.info["recheck"]["rate2_bound"] <= rate ** 2 + 1e-8
    res = check_invariance_samples(ell, A0, B0, np.eye(2), c, x_st, 1000, np.random.default_rng(2))
    assert res["ok"] and res["max_ratio"] <= rate ** 2 * (1 + REL)


# ----------------------------------------------------------------------------
# 4. infeasible cases: reported, never raised
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("L", [0.3, 10.0])
def test_large_L_is_infeasible_without_exception(L):
    ex = _hankel_example()
    ell = _solve(ex, L)
    print(f"\n[terminal] Hankel L={L:g}: feasible={ell.feasible}, {ell.solve_time_s:.3f} s, status={ell.status}")
    assert ell.feasible is False
    assert "infeasible" in ell.status
    assert not ell.contains(ex["psi_st"], ex["psi_st"])            # a NaN set contains nothing
    with pytest.raises(ValueError):
        ell.sqrt_P()


def test_steady_state_outside_the_constraints_is_infeasible():
    ex = _hankel_example()
    ell = robust_invariant_ellipsoid(ex["A"], ex["B"], ex["E"], 1e-3, ex["Ps"], ex["qs"], ex["H"], ex["g"], ex["C"],
                                     np.array([1.5, 0.0]), ex["u_st"])
    assert not ell.feasible and "SafeSet" in ell.status
    ell = robust_invariant_ellipsoid(ex["A"], ex["B"], ex["E"], 1e-3, ex["Ps"], ex["qs"], ex["H"], ex["g"], ex["C"],
                                     ex["x_st"], np.array([1.2]))
    assert not ell.feasible and "input" in ell.status


def test_recheck_rejects_tampered_solutions(hankel):
    ex, ells = hankel
    L = 1e-2
    ell = ells[L]
    args = (ex["A"], ex["B"], ex["E"], L, ex["Ps"], ex["qs"], ex["H"], ex["g"], ex["C"], ex["x_st"], ex["u_st"])
    assert recheck_ellipsoid(ell.P, ell.K, ell.tau, *args)["ok"]
    bad_K = recheck_ellipsoid(ell.P, 1.5 * ell.K, ell.tau, *args)
    assert not bad_K["ok"]
    bad_P = recheck_ellipsoid(0.5 * ell.P, ell.K, ell.tau, *args)      # a larger set leaves the constraints
    assert not bad_P["ok"] and "support" in bad_P["reason"]
    bad_tau = recheck_ellipsoid(ell.P, ell.K, 1e-6 * ell.tau, *args)
    assert not bad_tau["ok"]
    # the S-procedure bound is homogeneous: shrinking the set (P -> 2P, tau -> 2 tau) keeps it valid
    assert recheck_ellipsoid(2 * ell.P, ell.K, 2 * ell.tau, *args)["ok"]


# ----------------------------------------------------------------------------
# nominal case, user tau grid, SCS, helpers
# ----------------------------------------------------------------------------
def test_nominal_L0():
    ex = _hankel_example()
    ell = _solve(ex, 0.0)
    assert ell.feasible, ell.status
    assert ell.tau == 0.0
    res = check_invariance_samples(ell, ex["A"], ex["B"], ex["E"], 0.0, ex["psi_st"], 1000, np.random.default_rng(0),
                                   Ps=ex["Ps"], qs=ex["qs"], H=ex["H"], g=ex["g"], C=ex["C"], u_st=ex["u_st"])
    assert res["ok"], res


def test_user_tau_grid(hankel):
    ex, ells = hankel
    grid = [50.0, 75.0, 100.0, 200.0]
    ell = _solve(ex, 1e-2, tau_grid=grid)
    assert ell.feasible, ell.status
    assert ell.tau in grid and ell.info["n_sdp"] == len(grid)
    # the automatic search (grid + golden section) does at least as well
    assert ells[1e-2].info["log_det_Q"] >= ell.info["log_det_Q"] - 1e-6


def test_scs_never_returns_an_unchecked_set():
    ex = _hankel_example()
    ell = _solve(ex, 1e-2, solver="SCS", tau_grid=[75.0])
    if ell.feasible:
        assert ell.info["recheck"]["ok"]
    else:
        assert "infeasible" in ell.status or "error" in ell.status


def test_sqrt_P_and_contains(hankel):
    ex, ells = hankel
    ell = ells[1e-2]
    S = ell.sqrt_P()
    np.testing.assert_allclose(S, S.T, atol=1e-12)
    np.testing.assert_allclose(S @ S, ell.P, rtol=1e-9, atol=1e-9 * np.abs(ell.P).max())
    psi_st = ex["psi_st"]
    z = np.linalg.solve(S, np.eye(5)[0])          # ||S z|| = 1: on the boundary
    assert ell.contains(psi_st + 0.999 * z, psi_st) and not ell.contains(psi_st + 1.001 * z, psi_st)
    batch = ell.contains(np.stack([psi_st, psi_st + 2 * z]), psi_st)
    assert batch.tolist() == [True, False]
    assert ell.solve_time_s > 0
