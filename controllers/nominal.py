"""Nominal Koopman MPC: problem (7) of the paper."""
from __future__ import annotations

import numpy as np

from rkmpc_bench.koopman import prediction_matrix

from .base import StepStats
from .mpc import KoopmanMPC, assign, build_tracking_problem, condensed_tracking, matrix_sqrt
from .solvers import QPData

__all__ = ["NominalKoopmanMPC"]


class NominalKoopmanMPC(KoopmanMPC):
    """Koopman MPC that ignores the model error (problem (7), the usual Koopman MPC of [45]).

    The Hankel Koopman model ``(A, B, C)`` of eq. (2) is fitted by least squares
    on the dataset; each step solves

        min  sum_{t=1}^T (C Psi_t - x_target)' Q (C Psi_t - x_target) + sum_{t=0}^{T-1} u_t' R u_t
        s.t. Psi_0 = current lifted state, Psi_{t+1} = A Psi_t + B u_t,
             H u_t <= g,  P C Psi_t <= q  (t = 1..T)

    as the condensed QP of :meth:`qp_data` (``formulation: numeric``, default) or
    as the CVXPY problem built once with ``Parameter`` s (DPP, ``formulation:
    cvxpy``), re-solved each step. Parameters: see
    :class:`~rkmpc_bench.controllers.mpc.KoopmanMPC`. When (7) is infeasible the
    base class's fallback acts (shifted plan, then the input set's centre).
    """

    name = "nominal-kmpc"

    def _build(self, task) -> None:
        m = self.model_
        self.problem_ = build_tracking_problem(
            m.A_, m.B_, m.C_, task.P, task.q, task.H, task.g,
            matrix_sqrt(self.Q_), matrix_sqrt(self.R_), self.horizon,
        )
        # condensed (7): vec(Psi) = Phi psi0 + pred vec(U), with Phi's block t = A^t
        N, T = m.A_.shape[0], self.horizon
        Phi = [np.eye(N)]
        for _ in range(T):
            Phi.append(m.A_ @ Phi[-1])
        self._Phi = np.vstack(Phi)
        self._pred = prediction_matrix(m.A_, m.B_, T)
        Bx, Hc = condensed_tracking(self._pred, m.C_, self.Q_, self.R_, T)
        n = m.C_.shape[0]
        self._Bx, self._Hqp = Bx, 2.0 * Hc
        self._Cx = np.einsum("ij,tjk->tik", m.C_, self._Phi[N:].reshape(T, N, N)).reshape(n * T, N)
        self._Qbar = np.kron(np.eye(T), self.Q_)
        # H u_t <= g (6d) and P C Psi_t <= q (6e), t = 1..T, as rows of u
        PB = np.kron(np.eye(T), task.P) @ Bx
        self._rows = np.vstack([np.kron(np.eye(T), task.H), PB])
        self._PCx = np.kron(np.eye(T), task.P) @ self._Cx
        self._upper0 = np.concatenate([np.tile(task.g, T), np.tile(task.q, T)])
        self._n_in = task.H.shape[0] * T

    def qp_data(self, psi) -> QPData:
        """Problem (7) condensed at the lifted state ``psi``: ``min 1/2 u'Hu + f'u + c0  s.t.  A u <= b``.

        ``u = vec(U)``; with ``vec(Psi_1..Psi_T) = Phi psi + pred vec(U)`` the cost (4a) is
        :func:`~controllers.mpc.condensed_tracking`'s (``u_ref = 0``), the rows are (6d) and (6e).
        """
        r = self._Cx @ psi - self._xref
        Qr = self._Qbar @ r
        upper = self._upper0.copy()
        upper[self._n_in:] -= self._PCx @ psi
        return QPData(self._Hqp, 2.0 * (self._Bx.T @ Qr), self._rows, np.full(upper.shape, -np.inf), upper,
                      c0=float(r @ Qr))

    def _reset_extra(self, task) -> None:
        self.problem_.x_ref.value = np.tile(task.target[:, None], (1, self.horizon))
        self._xref = np.tile(task.target, self.horizon)

    def reference_problem(self, key: str = ""):
        return self.problem_.problem

    def _solve(self, psi):
        if self.numeric:
            assign(self.problem_.psi0, psi)   # the reference problem holds the step's data too (tests, bench)
            res = self._solve_numeric("", self.qp_data(psi), self.solver)
            if not self.solved(res.status):
                return None, StepStats(res.solver_time_s, res.status)
            U = res.x.reshape((-1, self.horizon), order="F")
            Psi = (self._Phi @ psi + self._pred @ res.x).reshape((psi.shape[0], self.horizon + 1), order="F")
            planned = (self.model_.C_ @ Psi).T
            return U, StepStats(res.solver_time_s, res.status, res.objective, planned_states=planned,
                                backoffs=np.zeros((planned.shape[0], self.task_.P.shape[0])))
        pb = self.problem_
        assign(pb.psi0, psi)
        status, t_solve = self._solve_problem(pb.problem)
        if self.solved(status):
            planned = (self.model_.C_ @ pb.Psi.value).T
            return pb.U.value.copy(), StepStats(t_solve, status, float(pb.problem.value), planned_states=planned,
                                                backoffs=np.zeros((planned.shape[0], self.task_.P.shape[0])))
        return None, StepStats(t_solve, status)
