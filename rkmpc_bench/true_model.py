"""The true discrete-time model of an env: privileged, for the suite's yardsticks only.

Data-driven controllers never see anything in this module. It serves the
privileged parts of the suite: the true-model oracle (``oracle-nmpc``), the
scenario certificates (:mod:`rkmpc_bench.certify`) and the runner's check of a
plan's back-offs on the true system (tube validity).

A :class:`TrueModel` is a snapshot an env hands out (``env.unwrapped.true_model()``,
or the model given to :class:`~rkmpc_bench.wrappers.TaskWrapper`). It describes
the env's own sampled-data dynamics under a zero-order hold on the *action*
(the normalised input a controller returns, clipped by the env to its action
box):

* one control step of length ``dt`` is ``substeps`` integration substeps;
* during control step ``k`` (``k = 0`` right after ``reset``), every substep is
  ``x <- substep(x, u, p_k)`` with the stage parameters ``p_k =
  stage_parameters(k)``: the model parameters in force then (a drift schedule
  included) and any deterministic input disturbance;
* :meth:`TrueModel.step` chains them and reproduces ``env.step`` to floating
  point round-off when the env injects no random uncertainty;
* :meth:`TrueModel.substep_casadi` is the same substep on CasADi symbols, for
  nonlinear programmes (multiple shooting at the substeps).

What a model cannot reproduce is named in :attr:`TrueModel.unmodelled`
(process and measurement noise are random; an approximate model such as the
quadrotor's rigid-body model, which stands in for pybullet, says so there too).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

__all__ = ["TrueModel", "true_model_of"]


@dataclass(frozen=True)
class TrueModel:
    """The env's own discrete-time dynamics (see the module docstring).

    Attributes
    ----------
    n, m : int
        State and action dimensions.
    dt : float
        Sampling time in seconds (one control step).
    substeps : int
        Integration substeps per control step (each of ``dt / substeps`` seconds).
    substep : callable ``(x, u, p) -> x_next``
        One substep on numpy arrays: ``x`` shape ``(n,)``, ``u`` the (clipped)
        action shape ``(m,)``, ``p`` the stage parameters.
    substep_casadi : callable ``(x, u, p) -> x_next``
        The same substep on CasADi ``SX``/``MX`` column vectors (``p`` may be
        numeric or symbolic).
    stage_parameters : callable ``k -> ndarray``
        The parameters in force during control step ``k``.
    action_low, action_high : ndarray, shape (m,)
        The action box the env clips to.
    unmodelled : tuple of str
        What ``env.step`` does that this model does not (empty: exact).
    exact : bool
        Whether :meth:`step` reproduces ``env.step`` to round-off when
        ``unmodelled`` holds only random uncertainty that is switched off.
    name : str
        Short description (for tables and messages).
    """

    n: int
    m: int
    dt: float
    substeps: int
    substep: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    substep_casadi: Callable[[Any, Any, Any], Any]
    stage_parameters: Callable[[int], np.ndarray]
    action_low: np.ndarray
    action_high: np.ndarray
    unmodelled: tuple[str, ...] = ()
    exact: bool = True
    name: str = "true model"
    info: dict = field(default_factory=dict)

    def clip(self, u) -> np.ndarray:
        """The action the env applies for ``u`` (clipped to the action box)."""
        return np.clip(np.asarray(u, dtype=np.float64).reshape(self.m), self.action_low, self.action_high)

    def step(self, x, u, k: int = 0) -> np.ndarray:
        """``x_{k+1}`` from ``x_k`` under action ``u`` held during control step ``k``."""
        p = self.stage_parameters(int(k))
        uc = self.clip(u)
        xk = np.asarray(x, dtype=np.float64)
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(self.substeps):
                xk = self.substep(xk, uc, p)
        return np.asarray(xk, dtype=np.float64)

    def rollout(self, x0, U, k0: int = 0) -> np.ndarray:
        """States ``x_0..x_T`` (shape ``(T + 1, n)``) under the actions ``U`` (shape ``(T, m)``) from step ``k0``."""
        U = np.asarray(U, dtype=np.float64).reshape(-1, self.m)
        X = np.empty((U.shape[0] + 1, self.n))
        X[0] = np.asarray(x0, dtype=np.float64)
        for j, u in enumerate(U):
            X[j + 1] = self.step(X[j], u, k0 + j)
        return X

    def step_casadi(self, x, u, p):
        """One control step on CasADi symbols (``substeps`` chained substeps, no clipping)."""
        for _ in range(self.substeps):
            x = self.substep_casadi(x, u, p)
        return x


def true_model_of(env) -> TrueModel | None:
    """The :class:`TrueModel` of ``env`` (through its wrappers), or ``None`` when it declares none.

    Looks for a ``true_model()`` method on the wrappers and the base env, the
    outermost first (a :class:`~rkmpc_bench.wrappers.TaskWrapper` with a
    user-given model answers before the env it wraps).
    """
    e = env
    while e is not None:
        if callable(getattr(type(e), "true_model", None)):
            model = e.true_model()
            if model is not None:
                return model
        inner = getattr(e, "env", None)
        e = inner if inner is not e else None
    return None
