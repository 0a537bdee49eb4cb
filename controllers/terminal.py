r"""Robustly invariant terminal ellipsoid for a Hankel Koopman model with Lipschitz model error.

The paper's terminal ball (Prop. 2/3) needs condition (14), which no gain
``K`` can satisfy for a Hankel model when ``L > 0``: the shift rows of
``A + B K`` give ``||A + B K||_op >= 1`` (ERRATA 5). This module certifies an
ellipsoid ``Omega = {Psi : (Psi - Psi_st)' P (Psi - Psi_st) <= 1}`` with a
linear feedback ``u = u_st + K (Psi - Psi_st)`` instead.

Main result. For the true lifted dynamics
``Psi+ = A Psi + B u + E eps_x(Psi, u)`` (label (D)) with ``eps_x``
``L``-Lipschitz in ``[Psi; u]`` and a steady state ``(Psi_st, u_st)``: if the
LMIs (I), (S), (U) hold in ``(Qh, Yh, tau)``, then ``P = tau Qh^{-1}`` and
``K = Yh Qh^{-1}`` make ``Omega`` robustly invariant with
``V(z+) <= rho^2 V(z)`` (``rho = rate``), and every point of ``Omega`` and
its feedback input satisfy the state and input constraints. (I) is jointly
convex in ``(Qh, Yh, tau)``; the only nonconvexity, ``log det`` in ``tau``,
is handled by one SDP for the smallest feasible ``tau`` and a 1-D search
above it, one SDP (the balanced form (I_tau)) per value. Every candidate is re-checked in the original ``P`` form in numpy (the
S-procedure matrix ``M(tau; P)`` and the support functions) and is discarded
if the re-check fails, so a solver error can never certify a set.

The proof (Lemma 1 to Step 7), the labels (D), (I), (S), (U), (M), (I_tau),
the handling of the nonconvexity, the margins of the re-check and the limits
of the theorem are in ``docs/terminal_set.md``.

Entry points: :func:`robust_invariant_ellipsoid` (the SDPs and re-check,
returns a :class:`TerminalEllipsoid`) and :func:`recheck_ellipsoid` (the
solver-free re-check). The sampling checks of the tests (the worst-case
error, invariance samples, the ERRATA 5 shift bound) are in
``tests/_helpers_terminal.py``. The controller
``rkmpc`` uses the ellipsoid as its terminal constraint (13b),
``||P^{1/2} (Psi_T - Psi_st)|| <= 1`` (:meth:`TerminalEllipsoid.sqrt_P`),
with ``terminal="ellipsoid"``.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from .base import SOLVED_STATUSES

__all__ = [
    "TerminalEllipsoid",
    "robust_invariant_ellipsoid",
    "recheck_ellipsoid",
]

#: Statuses that are a verdict (solved, infeasible or unbounded), not a failure to decide.
_DEFINITE = SOLVED_STATUSES | {"infeasible", "infeasible_inaccurate", "unbounded", "unbounded_inaccurate"}
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
#: default cap ``P^{-1} <= _CAP_FACTOR r_max^2 I``: semi-axes at most 10x the largest state-constraint radius
_CAP_FACTOR = 100.0
#: SCS settings for the fallback: tight tolerances, a bounded budget (its answer is re-checked anyway)
_SCS_OPTS = {"max_iters": 5000, "eps_abs": 1e-8, "eps_rel": 1e-8}


# ----------------------------------------------------------------------------
# result type
# ----------------------------------------------------------------------------
@dataclass
class TerminalEllipsoid:
    """Terminal set ``Omega = {Psi : (Psi - Psi_st)' P (Psi - Psi_st) <= 1}`` with its feedback.

    Attributes
    ----------
    P : ndarray, shape (N, N)
        Shape matrix. All-NaN when no candidate was found.
    K : ndarray, shape (m, N)
        Gain of ``u = u_st + K (Psi - Psi_st)``.
    tau : float
        S-procedure multiplier for ``(P, K)`` in the matrix ``M(tau; P)``, label
        (M) of ``docs/terminal_set.md`` (0 for ``L = 0``).
    feasible : bool
        True only if ``(P, K, tau)`` passed the P-form re-check
        (:func:`recheck_ellipsoid`).
    solve_time_s : float
        Wall time of :func:`robust_invariant_ellipsoid` (all SDPs plus re-checks).
    status : str
        Solver status, or the reason for infeasibility.
    rate : float
        Certified contraction ``V(z+) <= rate^2 V(z)``; 1 means invariance only.
    info : dict
        Diagnostics: ``tau_min``, ``candidates`` (one entry per SDP), ``recheck``
        (the returned candidate's re-check), margins ``b`` and ``e``,
        ``log_det_Q``, ``n_sdp``, ``solver_used``.
    """

    P: np.ndarray
    K: np.ndarray
    tau: float
    feasible: bool
    solve_time_s: float
    status: str
    rate: float = 1.0
    info: dict = field(default_factory=dict)

    def contains(self, psi, psi_st, tol: float = 0.0):
        """Whether ``(psi - psi_st)' P (psi - psi_st) <= 1 + tol``.

        ``psi`` can be a single lifted state, shape ``(N,)``, which gives a
        bool, or a stack of shape ``(k, N)``, which gives a bool array. The test
        is purely geometric: check :attr:`feasible` before relying on the set.
        A NaN ``P`` (no solution) contains nothing.
        """
        d = np.asarray(psi, dtype=float) - np.asarray(psi_st, dtype=float)
        v = np.einsum("...i,ij,...j->...", d, self.P, d)
        out = v <= 1.0 + tol
        return bool(out) if np.ndim(out) == 0 else out

    def value(self, psi, psi_st):
        """``V(psi - psi_st) = (psi - psi_st)' P (psi - psi_st)`` (vectorised over leading axes)."""
        d = np.asarray(psi, dtype=float) - np.asarray(psi_st, dtype=float)
        return np.einsum("...i,ij,...j->...", d, self.P, d)

    def sqrt_P(self) -> np.ndarray:
        """Symmetric ``P^{1/2}``, so that the terminal constraint is ``||P^{1/2} (psi - psi_st)|| <= 1``."""
        if not np.all(np.isfinite(self.P)):
            raise ValueError(f"sqrt_P: no shape matrix available (status: {self.status})")
        w, V = np.linalg.eigh(0.5 * (self.P + self.P.T))
        return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T

    def feedback(self, psi, psi_st, u_st) -> np.ndarray:
        """``u = u_st + K (psi - psi_st)``."""
        return np.asarray(u_st, dtype=float) + self.K @ (np.asarray(psi, dtype=float) - np.asarray(psi_st, dtype=float))


# ----------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------
def _sym(X: np.ndarray) -> np.ndarray:
    return 0.5 * (X + X.T)


def _inv_sqrt_psd(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P^{-1/2}, eigenvalues of P)`` for symmetric ``P``; ``P^{-1/2}`` is NaN if ``P`` is not > 0."""
    w, V = np.linalg.eigh(_sym(P))
    if w.size and w.min() <= 0.0:
        return np.full_like(P, np.nan), w
    return (V / np.sqrt(w)) @ V.T, w


def _rows(M, width: int, name: str) -> np.ndarray:
    if M is None:
        return np.zeros((0, width))
    arr = np.asarray(M, dtype=float)
    if arr.size == 0:
        return np.zeros((0, width))
    if arr.ndim == 1 and arr.shape[0] == width:
        arr = arr.reshape(1, -1)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name}: expected shape (k, {width}), got {arr.shape}")
    return arr


def _vec(v, size: int, name: str) -> np.ndarray:
    if v is None:
        arr = np.zeros(0)
    else:
        arr = np.atleast_1d(np.asarray(v, dtype=float)).ravel()
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},), got {arr.shape}")
    return arr


def _constraint_data(Ps, qs, H, g, C, x_st, u_st, N, m):
    """Directions and margins of the state rows ``c_i = C' p_i, b_i`` and input rows ``h_j, e_j``."""
    C = np.asarray(C, dtype=float)
    n = C.shape[0]
    if C.shape != (n, N):
        raise ValueError(f"C: expected shape (n, {N}), got {C.shape}")
    Ps = _rows(Ps, n, "Ps")
    qs = _vec(qs, Ps.shape[0], "qs") if Ps.shape[0] else np.zeros(0)
    H = _rows(H, m, "H")
    g = _vec(g, H.shape[0], "g") if H.shape[0] else np.zeros(0)
    x_st = _vec(x_st, n, "x_st")
    u_st = _vec(u_st, m, "u_st")
    Cs = (C.T @ Ps.T).T               # rows c_i' = p_i' C   (k_s, N)
    b = qs - Ps @ x_st                # state margins
    e = g - H @ u_st                  # input margins
    return Cs, b, H, e


# ----------------------------------------------------------------------------
# re-check in P form
# ----------------------------------------------------------------------------
def recheck_ellipsoid(P, K, tau, A, B, E, L, Ps, qs, H, g, C, x_st, u_st,
                      rate: float = 1.0, tol: float = 1e-9, support_rtol: float = 1e-12) -> dict:
    """Verify the theorem's conditions for given ``(P, K, tau)`` in numpy, without a solver.

    Checks (see "Re-check in P form" in ``docs/terminal_set.md``):

    1. ``P`` is finite, symmetric (to rounding) and positive definite;
    2. ``lambda_max(T S T) <= tol`` with
       ``S = [[A_K'PA_K - rate^2 P + tau L^2 (I + K'K), A_K'PE], [E'PA_K, E'PE - tau I]]``
       and ``T = diag(P^{-1/2}, tau^{-1/2} I)``. For ``L = 0`` the check is
       ``lambda_max(P^{-1/2}(A_K'PA_K - rate^2 P)P^{-1/2}) <= tol``;
    3. ``||P^{-1/2} C' p_i|| <= q_i - p_i . x_st`` and
       ``||P^{-1/2} K' h_j|| <= g_j - h_j . u_st``, up to a relative rounding
       of ``support_rtol``.

    Returns
    -------
    dict
        ``ok`` (bool), ``reason`` (str), ``s_max_eig`` (normalised, float),
        ``state_slack`` and ``input_slack`` (margin minus support, arrays),
        ``rate2_bound``, a certified upper bound on ``V(z+)/V(z)`` (when item 2
        passes), and ``p_eig_min``, ``p_cond``.
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    E = np.asarray(E, float)
    N, m = B.shape
    out = {"ok": False, "reason": "", "s_max_eig": float("nan"), "state_slack": np.zeros(0),
           "input_slack": np.zeros(0), "rate2_bound": float("inf"), "p_eig_min": float("nan"),
           "p_cond": float("nan")}
    P = np.asarray(P, float)
    K = np.asarray(K, float)
    if P.shape != (N, N) or K.shape != (m, N):
        out["reason"] = f"shape mismatch: P {P.shape}, K {K.shape}"
        return out
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(K)) and np.isfinite(tau)):
        out["reason"] = "non-finite P, K or tau"
        return out
    asym = np.abs(P - P.T).max()
    if asym > 1e-9 * max(1.0, np.abs(P).max()):
        out["reason"] = f"P not symmetric (max asymmetry {asym:.2e})"
        return out
    P = _sym(P)
    Pm12, w = _inv_sqrt_psd(P)
    out["p_eig_min"] = float(w.min())
    out["p_cond"] = float(w.max() / w.min()) if w.min() > 0 else float("inf")
    if not np.all(np.isfinite(Pm12)):
        out["reason"] = f"P not positive definite (min eigenvalue {w.min():.3e})"
        return out

    AK = A + B @ K
    if L > 0:
        if not tau > 0:
            out["reason"] = f"tau must be > 0 when L > 0 (got {tau})"
            return out
        GG = np.eye(N) + K.T @ K
        S11 = AK.T @ P @ AK - rate ** 2 * P + tau * L ** 2 * GG
        S12 = AK.T @ P @ E
        S22 = E.T @ P @ E - tau * np.eye(E.shape[1])
        S = np.block([[S11, S12], [S12.T, S22]])
        T = np.zeros_like(S)
        T[:N, :N] = Pm12
        T[N:, N:] = np.eye(E.shape[1]) / math.sqrt(tau)
        St = _sym(T @ S @ T)
    else:
        St = _sym(Pm12 @ (AK.T @ P @ AK - rate ** 2 * P) @ Pm12)
    s_max = float(np.linalg.eigvalsh(St).max())
    out["s_max_eig"] = s_max
    if s_max <= tol:
        t = max(s_max, 0.0)
        out["rate2_bound"] = float(rate ** 2 + t * (1.0 + rate ** 2 + t)) if L > 0 else float(rate ** 2 + t)

    Cs, b, Hm, e = _constraint_data(Ps, qs, H, g, C, x_st, u_st, N, m)
    sup_s = np.linalg.norm(Cs @ Pm12, axis=1) if Cs.shape[0] else np.zeros(0)   # ||P^{-1/2} c_i||
    KH = (K.T @ Hm.T).T if Hm.shape[0] else np.zeros((0, N))                      # rows (K' h_j)'
    sup_u = np.linalg.norm(KH @ Pm12, axis=1) if KH.shape[0] else np.zeros(0)
    out["state_slack"] = b - sup_s
    out["input_slack"] = e - sup_u

    reasons = []
    if s_max > tol:
        reasons.append(f"S-procedure matrix not <= 0 (normalised lambda_max {s_max:.3e} > tol {tol:.1e})")
    bad_s = out["state_slack"] < -support_rtol * np.maximum(1.0, np.abs(sup_s))
    bad_u = out["input_slack"] < -support_rtol * np.maximum(1.0, np.abs(sup_u))
    if np.any(bad_s):
        i = int(np.argmin(out["state_slack"]))
        reasons.append(f"state row {i}: support {sup_s[i]:.6g} > margin {b[i]:.6g}")
    if np.any(bad_u):
        j = int(np.argmin(out["input_slack"]))
        reasons.append(f"input row {j}: support {sup_u[j]:.6g} > margin {e[j]:.6g}")
    out["ok"] = not reasons
    out["reason"] = "; ".join(reasons) if reasons else "passed"
    return out


# ----------------------------------------------------------------------------
# SDP
# ----------------------------------------------------------------------------
class _Sdp:
    """The SDPs of ``docs/terminal_set.md`` (labels (I), (I_tau), (S), (U) there).

    ``mode="tau"``   : variables ``(Q, Y)``, fixed multiplier (``Parameter`` ``sqrt(tau)``), the
                       balanced LMI (I_tau) with (S), (U); maximise ``log det Q``.
    ``mode="nominal"``: ``L = 0``: the nominal LMI with (S), (U); maximise ``log det Q``.
    ``mode="tau_min"``: variables ``(Qh, Yh, tau)`` (``Qh = tau Q``), the tau-free LMI (I) with the
                       tau-linear (S), (U); minimise ``tau``.
    ``q_cap`` adds ``Q <= q_cap I`` (``Qh <= tau q_cap I``).
    """

    def __init__(self, A, B, E, L, Cs, b, Hm, e, rate2, q_cap, mode, w22=1.0):
        N, m = B.shape
        nw = E.shape[1]
        Z = np.zeros
        self.mode = mode
        Qv = cp.Variable((N, N), symmetric=True, name="Q")
        Yv = cp.Variable((m, N), name="Y")
        AQ = A @ Qv + B @ Yv
        cons = []
        if mode == "tau":
            sq = cp.Parameter(pos=True, name="sqrt_tau", value=1.0)
            isq = cp.Parameter(pos=True, name="inv_sqrt_tau", value=1.0)
            self.sq, self.isq = sq, isq
            lmi = cp.bmat([
                [rate2 * Qv, Z((N, nw)), AQ.T, L * sq * Qv, L * sq * Yv.T],
                [Z((nw, N)), w22 * np.eye(nw), isq * E.T, Z((nw, N)), Z((nw, m))],
                [AQ, isq * E, Qv, Z((N, N)), Z((N, m))],
                [L * sq * Qv, Z((N, nw)), Z((N, N)), np.eye(N), Z((N, m))],
                [L * sq * Yv, Z((m, nw)), Z((m, N)), Z((m, N)), np.eye(m)],
            ])
            scale = None
        elif mode == "nominal":
            lmi = cp.bmat([[rate2 * Qv, AQ.T], [AQ, Qv]])
            scale = None
        elif mode == "tau_min":
            scale = cp.Variable(nonneg=True, name="tau")
            self.tau_var = scale
            lmi = cp.bmat([
                [rate2 * Qv, Z((N, nw)), AQ.T, L * Qv, L * Yv.T],
                [Z((nw, N)), w22 * np.eye(nw), E.T, Z((nw, N)), Z((nw, m))],
                [AQ, E, Qv, Z((N, N)), Z((N, m))],
                [L * Qv, Z((N, nw)), Z((N, N)), np.eye(N), Z((N, m))],
                [L * Yv, Z((m, nw)), Z((m, N)), Z((m, N)), np.eye(m)],
            ])
        else:  # pragma: no cover - internal
            raise ValueError(mode)
        cons.append(0.5 * (lmi + lmi.T) >> 0)
        for c, bi in zip(Cs, b):
            cons.append(c @ Qv @ c <= (bi ** 2 if scale is None else scale * bi ** 2))
        for h, ej in zip(Hm, e):
            hY = cp.reshape(h @ Yv, (1, N), order="C")
            corner = np.array([[ej ** 2]]) if scale is None else cp.reshape(scale * ej ** 2, (1, 1), order="C")
            blk = cp.bmat([[corner, hY], [hY.T, Qv]])
            cons.append(0.5 * (blk + blk.T) >> 0)
        if q_cap is not None and np.isfinite(q_cap):
            cap = q_cap * np.eye(N) if scale is None else scale * (q_cap * np.eye(N))
            cons.append(cap - Qv >> 0)
        if mode == "tau_min":
            self.prob = cp.Problem(cp.Minimize(scale), cons + [Qv >> 1e-9 * np.eye(N)])
        else:
            self.prob = cp.Problem(cp.Maximize(cp.log_det(Qv)), cons)
        self.Q, self.Y = Qv, Yv

    def set_tau(self, tau: float) -> None:
        self.sq.value = math.sqrt(tau)
        self.isq.value = 1.0 / math.sqrt(tau)

    def solve(self, solver: str, fallback: str | None) -> tuple[str, str, float]:
        """Solve; fall back to the other solver only on an error or an unrecognised status.

        Returns ``(status, solver_used, seconds)``; never raises.
        """
        t0 = time.perf_counter()
        status, used = "not_run", solver
        for s in [solver] + ([fallback] if fallback and fallback != solver else []):
            used = s
            try:
                opts = dict(_SCS_OPTS) if s == "SCS" else {}
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    self.prob.solve(solver=s, **opts)
                status = str(self.prob.status)
            except (cp.SolverError, ValueError, ArithmeticError) as exc:   # noqa: PERF203
                status = f"solver_error: {type(exc).__name__}: {exc}"[:200]
                continue
            if status in _DEFINITE:
                break
        return status, used, time.perf_counter() - t0


# ----------------------------------------------------------------------------
# main entry point
# ----------------------------------------------------------------------------
def robust_invariant_ellipsoid(A, B, E, L, Ps, qs, H, g, C, x_st, u_st, tau_grid=None, solver="CLARABEL", *,
                               rate: float = 1.0, margin: float = 1e-6, recheck_tol: float = 1e-9,
                               n_grid: int = 10, grid_span: float = 1e3, refine_iters: int = 8,
                               q_cap: float | None = None, fallback: str | None = "auto") -> TerminalEllipsoid:
    """Largest-volume robustly invariant ellipsoid ``{z : z' P z <= 1}`` with feedback ``u = u_st + K z``.

    Solves the SDPs of ``docs/terminal_set.md`` (theorem: (I), (S), (U)), maximising
    ``log det P^{-1}`` over the multiplier ``tau``. Every candidate is re-checked
    in P form (:func:`recheck_ellipsoid`), and only a candidate that passes can
    be returned as feasible. The function never raises on an infeasible or
    failed solve: it returns ``feasible=False`` with the reason in ``status``.

    Parameters
    ----------
    A : (N, N), B : (N, m), E : (N, n_w)
        Model ``Psi+ = A Psi + B u + E eps_x``.
    L : float
        Lipschitz constant of ``eps_x`` in ``[Psi; u]`` (``>= 0``; 0 = nominal invariance).
    Ps : (k_s, n), qs : (k_s,)
        SafeSet ``Ps x <= qs`` on ``x = C Psi`` (may be empty).
    H : (k_u, m), g : (k_u,)
        Input set ``H u <= g`` (may be empty).
    C : (n, N)
        State projection.
    x_st : (n,), u_st : (m,)
        Steady state. Only the margins ``qs - Ps x_st`` and ``g - H u_st`` are used.
    tau_grid : sequence of float, optional
        Multipliers to try, with no refinement. Default: automatic, ``tau_min``
        from one SDP, then a log grid of ``n_grid`` points on
        ``[tau_min, grid_span tau_min]`` and ``refine_iters`` golden-section
        steps. Ignored for ``L = 0``.
    solver : str
        ``"CLARABEL"`` (default; falls back to SCS) or ``"SCS"`` (falls back to CLARABEL).
    rate : float, keyword
        Certified contraction ``V(z+) <= rate^2 V(z)``, ``0 < rate <= 1``.
    margin : float, keyword
        Tightening ``delta`` applied inside the SDPs: ``rate^2 - delta``, a
        ``(1 - delta) I`` block for ``w``, and ``(1 - delta) b``,
        ``(1 - delta) e``. The solution then passes the exact re-check despite
        the solver's tolerance (normalised S-procedure eigenvalue about ``-delta``).
    recheck_tol : float, keyword
        Tolerance on the normalised S-procedure eigenvalue (see :func:`recheck_ellipsoid`).
    fallback : str or None, keyword
        Solver tried when the first one errors or returns an unrecognised
        status. ``"auto"`` (default) uses SCS for CLARABEL and CLARABEL for
        SCS; ``None`` disables the fallback. On hard or infeasible multipliers
        the SCS fallback costs about 3 s per SDP at N = 11 and rarely passes
        the re-check.
    q_cap : float, keyword, optional
        Upper bound ``P^{-1} <= q_cap I``, which keeps every SDP bounded (see
        ``docs/terminal_set.md``). ``None`` (default) gives ``100 max_i (b_i / ||c_i||)^2``,
        i.e. semi-axes at most 10 times the largest state-constraint radius, or 1
        with no state rows. ``numpy.inf`` disables the cap.

    Returns
    -------
    TerminalEllipsoid
    """
    t_start = time.perf_counter()
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    E = np.asarray(E, float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    if E.ndim == 1:
        E = E.reshape(-1, 1)
    N, m = B.shape
    if A.shape != (N, N) or E.shape[0] != N:
        raise ValueError(f"shapes: A {A.shape}, B {B.shape}, E {E.shape} are inconsistent")
    L = float(L)
    if not (np.isfinite(L) and L >= 0):
        raise ValueError(f"L: expected a finite number >= 0, got {L!r}")
    if not (0 < rate <= 1):
        raise ValueError(f"rate: expected 0 < rate <= 1, got {rate!r}")
    if not (0 <= margin < 1) or margin >= rate ** 2:
        raise ValueError(f"margin: expected 0 <= margin < min(1, rate^2), got {margin!r}")
    solver = str(solver).upper()
    if fallback == "auto":
        fallback = "SCS" if solver != "SCS" else "CLARABEL"
    elif fallback is not None:
        fallback = str(fallback).upper()
    Cs, b, Hm, e = _constraint_data(Ps, qs, H, g, C, x_st, u_st, N, m)
    info: dict = {"b": b.copy(), "e": e.copy(), "candidates": [], "tau_min": float("nan"), "n_sdp": 0,
                  "solver_used": None, "q_cap": q_cap, "L": L, "margin": margin}

    nan_P, nan_K = np.full((N, N), np.nan), np.full((m, N), np.nan)

    def _fail(status: str, P=nan_P, K=nan_K, tau=float("nan")) -> TerminalEllipsoid:
        return TerminalEllipsoid(P=P, K=K, tau=float(tau), feasible=False,
                                 solve_time_s=time.perf_counter() - t_start, status=status, rate=rate, info=info)

    # --- margins: the steady state must lie strictly inside the constraint sets
    nz_s = np.linalg.norm(Cs, axis=1) > 0 if Cs.shape[0] else np.zeros(0, bool)
    nz_u = np.linalg.norm(Hm, axis=1) > 0 if Hm.shape[0] else np.zeros(0, bool)
    if np.any(b[~nz_s] < 0) or np.any(e[~nz_u] < 0):
        return _fail("infeasible: a constraint with a zero row is violated (0 <= offset fails)")
    if np.any(b[nz_s] <= 0):
        i = int(np.flatnonzero(nz_s)[np.argmin(b[nz_s])])
        return _fail(f"infeasible: steady state not strictly inside SafeSet (row {i}, margin {b[i]:.3g} <= 0)")
    if np.any(e[nz_u] < 0):
        j = int(np.flatnonzero(nz_u)[np.argmin(e[nz_u])])
        return _fail(f"infeasible: steady-state input violates the input set (row {j}, margin {e[j]:.3g} < 0)")
    Cs, b, Hm, e = Cs[nz_s], b[nz_s], Hm[nz_u], e[nz_u]
    b_s, e_s = (1.0 - margin) * b, (1.0 - margin) * e
    rate2_s = rate ** 2 - margin          # with w22 = 1 - margin: normalised S <= -margin I (docs/terminal_set.md)
    w22 = 1.0 - margin

    radii2 = (b / np.linalg.norm(Cs, axis=1)) ** 2 if Cs.shape[0] else np.zeros(0)
    if q_cap is None:
        q_cap = _CAP_FACTOR * float(radii2.max()) if radii2.size else 1.0
        info["q_cap_auto"] = True
    info["q_cap"] = q_cap

    best: dict = {"logdet": -np.inf}

    def _evaluate(sdp: _Sdp, tau_val: float) -> float:
        """Solve at one multiplier, recover (P, K), re-check in P form; returns log det Q, or -inf."""
        if sdp.mode == "tau":
            sdp.set_tau(tau_val)
        status, used, secs = sdp.solve(solver, fallback)
        info["n_sdp"] += 1
        rec = {"tau": float(tau_val), "status": status, "solver": used, "seconds": secs,
               "log_det_Q": -np.inf, "recheck": None, "s_max_eig": float("nan")}
        info["candidates"].append(rec)
        if status not in SOLVED_STATUSES or sdp.Q.value is None:
            return -np.inf
        Q = _sym(np.asarray(sdp.Q.value))
        Y = np.asarray(sdp.Y.value)
        wq = np.linalg.eigvalsh(Q)
        if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(Y))) or wq.min() <= 0:
            rec["status"] = f"{status} (Q not positive definite)"
            return -np.inf
        K = np.linalg.solve(Q, Y.T).T                      # K = Y Q^{-1}  (Q symmetric)
        P = _sym(np.linalg.inv(Q))                         # P = Q^{-1}
        logdet = float(np.sum(np.log(wq)))
        # exact margins b, e here (the SDP used the tightened ones); the state rows are
        # passed as lifted-space directions c_i with C = I, x_st = 0
        chk = recheck_ellipsoid(P, K, tau_val, A, B, E, L, Cs, b, Hm, e, np.eye(N), np.zeros(N), np.zeros(m),
                                rate=rate, tol=recheck_tol)
        rec.update(recheck=chk["reason"], s_max_eig=chk["s_max_eig"], log_det_Q=logdet)
        if not chk["ok"]:
            if "fallback" not in best or logdet > best["fallback"][0]:
                best["fallback"] = (logdet, P, K, tau_val, chk)
            return -np.inf
        if logdet > best["logdet"]:
            best.update(logdet=logdet, P=P, K=K, tau=tau_val, status=status, solver=used)
        return logdet

    try:
        if L == 0:
            _evaluate(_Sdp(A, B, E, 0.0, Cs, b_s, Hm, e_s, rate2_s, q_cap, "nominal"), 0.0)
        else:
            sdp = _Sdp(A, B, E, L, Cs, b_s, Hm, e_s, rate2_s, q_cap, "tau", w22)
            if tau_grid is not None:
                taus = [float(t) for t in np.atleast_1d(np.asarray(tau_grid, float)) if t > 0 and np.isfinite(t)]
                if not taus:
                    return _fail("invalid tau_grid: no positive finite multiplier")
                for t in taus:
                    _evaluate(sdp, t)
            else:
                tsdp = _Sdp(A, B, E, L, Cs, b_s, Hm, e_s, rate2_s, q_cap, "tau_min", w22)
                st, used, secs = tsdp.solve(solver, fallback)
                info["n_sdp"] += 1
                if st == "infeasible_inaccurate" and fallback:
                    # an inaccurate infeasibility verdict is confirmed by the other solver
                    st2, used2, secs2 = tsdp.solve(fallback, None)
                    info["n_sdp"] += 1
                    secs += secs2
                    if st2 in SOLVED_STATUSES or st2 == "infeasible":
                        st, used = st2, used2
                info["tau_min_status"], info["tau_min_seconds"] = st, secs
                if st in ("infeasible", "infeasible_inaccurate"):
                    return _fail(f"infeasible: no (P, K, tau) satisfies the robust-invariance LMI together with "
                                 f"the constraints for any tau (min-tau SDP: {st}, {used}); L = {L:g} is too "
                                 f"large for this model and constraint set")
                if st in SOLVED_STATUSES and tsdp.tau_var.value is not None and tsdp.tau_var.value > 0:
                    tau_min = float(tsdp.tau_var.value)
                    log_lo, log_hi = math.log(tau_min) + 1e-3, math.log(tau_min * grid_span)
                else:
                    # no usable tau_min: a wide grid around the natural scale 1/r^2 (tau >= lambda_max(E'PE))
                    r2 = float(np.median(radii2)) if radii2.size else 1.0
                    tau_min = float("nan")
                    log_lo, log_hi = math.log(1e-4 / r2), math.log(1e4 / r2)
                    info["tau_min_status"] = f"{st} (wide default grid used)"
                info["tau_min"] = tau_min
                grid = np.linspace(log_lo, log_hi, max(int(n_grid), 2))
                vals = [_evaluate(sdp, math.exp(s)) for s in grid]
                k = int(np.argmax(vals))
                if np.isfinite(vals[k]) and refine_iters > 0:
                    # golden-section search on log tau in the bracket of the best grid point
                    step = grid[1] - grid[0]
                    lo = grid[k - 1] if k > 0 else (math.log(tau_min) + 1e-6 if np.isfinite(tau_min) else grid[0] - step)
                    hi = grid[k + 1] if k + 1 < len(grid) else grid[k] + step
                    x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
                    f1, f2 = _evaluate(sdp, math.exp(x1)), _evaluate(sdp, math.exp(x2))
                    for _ in range(int(refine_iters)):
                        if f1 >= f2:
                            hi, x2, f2 = x2, x1, f1
                            x1 = hi - _GOLDEN * (hi - lo)
                            f1 = _evaluate(sdp, math.exp(x1))
                        else:
                            lo, x1, f1 = x1, x2, f2
                            x2 = lo + _GOLDEN * (hi - lo)
                            f2 = _evaluate(sdp, math.exp(x2))
    except Exception as exc:  # noqa: BLE001 - a numerical failure is reported, never raised
        return _fail(f"error: {type(exc).__name__}: {exc}"[:300])

    if not np.isfinite(best["logdet"]):
        statuses = sorted({c["status"] for c in info["candidates"]})
        if "fallback" in best:
            _, P, K, tau, chk = best["fallback"]
            info["recheck"] = chk
            return _fail(f"infeasible: the P-form re-check failed for every candidate (best: {chk['reason']}; "
                         f"solver statuses {statuses})", P=P, K=K, tau=tau)
        return _fail(f"infeasible: no SDP returned a solution (statuses {statuses})")

    P, K, tau = best["P"], best["K"], best["tau"]
    # final re-check with the caller's own data (state rows through C, margins from x_st, u_st)
    chk = recheck_ellipsoid(P, K, tau, A, B, E, L, Ps, qs, H, g, C, x_st, u_st, rate=rate, tol=recheck_tol)
    info.update(recheck=chk, log_det_Q=best["logdet"], solver_used=best["solver"])
    if not chk["ok"]:
        return _fail(f"infeasible: final P-form re-check failed ({chk['reason']})", P=P, K=K, tau=tau)
    return TerminalEllipsoid(P=P, K=K, tau=float(tau), feasible=True, solve_time_s=time.perf_counter() - t_start,
                             status=f"{best['status']} ({best['solver']}); P-form re-check passed",
                             rate=rate, info=info)
