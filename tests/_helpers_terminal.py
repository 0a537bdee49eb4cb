"""Test helpers for the terminal ellipsoid: sampling checks of ``controllers/terminal.py``'s certificates.

Moved here from ``controllers/terminal.py``, where nothing but the tests used
them: :func:`worst_case_error` (the exact worst-case error increment),
:func:`check_invariance_samples` (a sampling check of robust invariance) and
:func:`hankel_shift_norm_bound` (the ERRATA 5 lower bound on
``||A + B K||_op``). The theory they check is in ``docs/terminal_set.md``.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.optimize

from rkmpc_bench.controllers.terminal import TerminalEllipsoid, _inv_sqrt_psd, _sym

__all__ = ["worst_case_error", "check_invariance_samples", "hankel_shift_norm_bound"]


def hankel_shift_norm_bound(A: np.ndarray, B: np.ndarray, tol: float = 1e-12) -> float:
    """A lower bound on ``||A + B K||_op`` valid for every ``K`` (ERRATA 5).

    It is the largest norm of a row of ``A`` for which the row of ``B`` is zero,
    since ``K`` cannot change such a row. For a Hankel model with ``d_x >= 1``
    this is at least 1: the rows that copy ``x_t`` into the ``x_{t-1}`` slot are
    unit rows. It is 0 if every row of ``B`` is nonzero.
    """
    free = np.linalg.norm(B, axis=1) <= tol
    return float(np.linalg.norm(A[free], axis=1).max()) if np.any(free) else 0.0


def worst_case_error(P: np.ndarray, E: np.ndarray, a: np.ndarray, radius: float) -> np.ndarray:
    """Exact maximiser of ``(a + E w)' P (a + E w)`` over ``||w|| <= radius``.

    The objective ``w'Gw + 2 gam'w + const``, with ``G = E'PE >= 0`` and
    ``gam = E'Pa``, is convex, so the maximum lies on the sphere
    ``||w|| = radius``. The KKT conditions of this trust-region problem are
    ``(mu I - G) w = gam`` with ``mu >= lambda_max(G)`` (the second-order
    condition for a global maximiser). With ``G = U diag(lam) U'`` and
    ``gam_U = U' gam``:

    * easy case (``gam_U`` has a component on the top eigenspace):
      ``w(mu) = U diag(1/(mu - lam)) gam_U``, whose norm decreases strictly on
      ``(lam_1, inf)``. The secular equation ``||w(mu)|| = radius`` has exactly
      one root in ``[lam_1 + |gam_top|/radius, lam_1 + ||gam||/radius]``,
      found with Brent's method;
    * hard case (``gam_U`` orthogonal to the top eigenspace): let
      ``w0 = sum_{lam_i < lam_1} gam_i/(lam_1 - lam_i) u_i``. If
      ``||w0|| <= radius``, then ``w = w0 + t v_1`` with
      ``t = sqrt(radius^2 - ||w0||^2)``. Otherwise the root lies in
      ``(lam_1, lam_1 + ||gam||/radius]``.

    The result is compared with ``+-radius v_1`` and ``radius gam/||gam||``, and
    the best of these is returned. This guards against rounding in
    near-hard cases.
    """
    P = _sym(np.asarray(P, float))
    E = np.asarray(E, float)
    a = np.asarray(a, float)
    nw = E.shape[1]
    if radius <= 0:
        return np.zeros(nw)
    G = _sym(E.T @ P @ E)
    gam = E.T @ P @ a
    lam, U = np.linalg.eigh(G)
    lam, U = lam[::-1], U[:, ::-1]                          # descending
    gU = U.T @ gam
    lam1 = lam[0]
    top = lam >= lam1 - 1e-12 * max(1.0, abs(lam1))
    gnorm = float(np.linalg.norm(gam))
    gtop = float(np.linalg.norm(gU[top]))

    def f(w):
        r = a + E @ w
        return float(r @ P @ r)

    def w_of(mu):
        return U @ (gU / (mu - lam))

    cands = [radius * U[:, 0], -radius * U[:, 0]]
    if gnorm > 0:
        cands.append(radius * gam / gnorm)
    if gtop > 1e-14 * max(gnorm, 1e-300):
        lo, hi = lam1 + gtop / radius, lam1 + gnorm / radius
        if hi > lo:
            phi = lambda mu: float(np.linalg.norm(w_of(mu))) - radius  # noqa: E731
            flo, fhi = phi(lo), phi(hi)
            if flo <= 0:
                mu = lo
            elif fhi >= 0:
                mu = hi
            else:
                mu = scipy.optimize.brentq(phi, lo, hi, xtol=1e-15 * max(1.0, abs(hi)), rtol=1e-15, maxiter=500)
        else:
            mu = lo
        w = w_of(mu)
        nrm = np.linalg.norm(w)
        cands.append(w * (radius / nrm) if nrm > 0 else w)
    else:
        rest = ~top
        w0 = U[:, rest] @ (gU[rest] / (lam1 - lam[rest])) if np.any(rest) else np.zeros(nw)
        n0 = float(np.linalg.norm(w0))
        if n0 <= radius:
            t = math.sqrt(max(radius ** 2 - n0 ** 2, 0.0))
            cands += [w0 + t * U[:, 0], w0 - t * U[:, 0]]
        else:
            def phi(mu):
                return float(np.linalg.norm(U[:, rest] @ (gU[rest] / (mu - lam[rest])))) - radius
            hi = lam1 + gnorm / radius
            mu = scipy.optimize.brentq(phi, lam1 + 1e-300 + 1e-15 * max(1.0, abs(lam1)), hi, xtol=1e-15, maxiter=500) \
                if phi(hi) < 0 else hi
            w = U[:, rest] @ (gU[rest] / (mu - lam[rest]))
            cands.append(w * (radius / np.linalg.norm(w)))
    vals = [f(w) for w in cands]
    return cands[int(np.argmax(vals))]


def check_invariance_samples(ell: TerminalEllipsoid, A, B, E, L, psi_st, n_samples, rng, *,
                             n_random_w: int = 8, Ps=None, qs=None, H=None, g=None, C=None, u_st=None,
                             rtol: float = 1e-7) -> dict:
    """Sampling check of robust invariance under the worst-case error the Lipschitz bound allows.

    Points ``z = P^{-1/2} v`` are drawn with ``v`` uniform in the unit ball
    (half of the samples, the interior) or on the unit sphere (the other half,
    the boundary of ``Omega``). The ``2N`` principal semi-axes ``+-P^{-1/2} e_k``
    are added. For each point the feedback ``u = u_st + K z`` is applied, and
    ``w`` ranges over the exact worst case (:func:`worst_case_error`, radius
    ``L ||[z; K z]||``) and ``n_random_w`` random directions of the same
    norm. The next point is ``A_K z + E w``, i.e. (D) with an error increment
    allowed by Lemma 1 (both in ``docs/terminal_set.md``).

    If ``Ps, qs, C`` (and ``H, g, u_st``) are given, every sampled point and
    every successor is also tested against ``Ps C Psi <= qs`` and
    ``H u <= g``. The successors lie in ``Omega``, so the test also covers
    the next step.

    Returns
    -------
    dict
        ``n_points``; ``max_V_next``, the largest ``V(z+)`` (<= 1 for
        invariance); ``max_ratio``, the largest ``V(z+)/V(z)`` (<= rate^2);
        ``n_outside``, the successors with ``V > 1 + rtol``; ``worst_ge_random``,
        True if the worst-case ``w`` was never beaten by a random direction
        (to 1e-12 relative); ``max_state_violation`` and
        ``max_input_violation``, the largest ``lhs - rhs`` (<= 0 when safe;
        NaN if the constraints were not given); ``ok``, True if all of these
        passed.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    E = np.asarray(E, float)
    psi_st = np.asarray(psi_st, float)
    N = A.shape[0]
    P, K = ell.P, ell.K
    Pm12, _ = _inv_sqrt_psd(P)
    if not np.all(np.isfinite(Pm12)):
        return {"ok": False, "reason": "P not positive definite", "n_points": 0}
    AK = A + B @ K
    n_int = n_samples // 2
    n_bnd = n_samples - n_int
    V = rng.standard_normal((n_samples, N))
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    V[:n_int] *= rng.uniform(size=(n_int, 1)) ** (1.0 / N)
    V = np.vstack([V, np.eye(N), -np.eye(N)])
    Z = V @ Pm12                                             # rows z' = v' P^{-1/2}

    def Vf(z):
        return float(z @ P @ z)

    have_s = Ps is not None and qs is not None and C is not None
    have_u = H is not None and g is not None and u_st is not None
    if have_s:
        Ps_ = np.atleast_2d(np.asarray(Ps, float))
        qs_ = np.asarray(qs, float)
        C_ = np.asarray(C, float)
    if have_u:
        H_ = np.atleast_2d(np.asarray(H, float))
        g_ = np.asarray(g, float)
        u_st_ = np.asarray(u_st, float)
    max_s = max_u = -np.inf
    max_V_next = max_ratio = -np.inf
    n_out = 0
    worst_ok = True
    for z in Z:
        v0 = Vf(z)
        rad = L * float(np.linalg.norm(np.concatenate([z, K @ z])))
        a = AK @ z
        succ = []
        w_star = worst_case_error(P, E, a, rad)
        succ.append(a + E @ w_star)
        v_star = Vf(succ[0])
        for _ in range(n_random_w if rad > 0 else 0):
            d = rng.standard_normal(E.shape[1])
            zr = a + E @ (rad * d / np.linalg.norm(d))
            vr = Vf(zr)
            if vr > v_star * (1 + 1e-12) + 1e-300:
                worst_ok = False
            succ.append(zr)
        for zn in succ:
            vn = Vf(zn)
            max_V_next = max(max_V_next, vn)
            if vn > 1.0 + rtol:
                n_out += 1
            if v0 > 0:
                max_ratio = max(max_ratio, vn / v0)
        for zz in [z] + succ:
            if have_s:
                max_s = max(max_s, float(np.max(Ps_ @ (C_ @ (psi_st + zz)) - qs_)))
            if have_u:
                max_u = max(max_u, float(np.max(H_ @ (u_st_ + K @ zz) - g_)))
    res = {
        "n_points": int(Z.shape[0]),
        "max_V_next": float(max_V_next),
        "max_ratio": float(max_ratio),
        "n_outside": int(n_out),
        "worst_ge_random": bool(worst_ok),
        "max_state_violation": float(max_s) if have_s else float("nan"),
        "max_input_violation": float(max_u) if have_u else float("nan"),
    }
    tol_c = 1e-9
    res["ok"] = bool(n_out == 0 and worst_ok and (not have_s or max_s <= tol_c) and (not have_u or max_u <= tol_c))
    return res
