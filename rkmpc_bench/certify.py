"""Scenario certificates: what each scenario allows under the env's TRUE model.

A safe-control benchmark has to say what was achievable. For one scenario
(initial state ``x_0``, target ``x_ref``, ``T`` = the experiment's
``episode_steps`` control steps) a :class:`Certificate` holds the answers of
two whole-episode optimal control problems on the env's true discrete-time
model (:class:`rkmpc_bench.true_model.TrueModel`, privileged: no controller
sees it), with the input held over each control step of ``dt`` seconds and
the input set ``action_low <= u_t <= action_high`` and ``H u_t <= g`` of the
task (in action units):

**Stage 1, the least worst violation.**

.. math::

    v^* = \\min_{u_0..u_{T-1}} \\; \\max_{t = 1..T} \\; \\max_i \\, (P x_t - q)_i

(state units of the rows of ``P``; for the suite's boxes, distance to the
nearest bound). It is solved in epigraph form, ``min s`` subject to
``P x_t - q <= s`` for ``t = 1..T``, so ``x_0`` (given) does not count, as in
:func:`rkmpc_bench.metrics.episode_metrics`. ``v* <= 0`` means a path
exists that never leaves the safe set, with margin ``-v*``
(``safe_feasible``); ``v* > 0`` means every input sequence violates by at
least about ``v*`` (``unavoidable``).

**Stage 2, the least tracking cost among the least-violating paths.**

.. math::

    J^* = \\min \\sum_{t=0}^{T-1} (x_{t+1} - x_{ref})^\\top Q (x_{t+1} - x_{ref})
          + u_t^\\top R u_t
    \\quad \\text{s.t.} \\quad \\max_{t=1..T} \\max_i (P x_t - q)_i \\le \\max(v^*, 0) + \\tau

with ``tau`` = :data:`STAGE2_TOL` (``1e-6``) and ``J`` exactly
:func:`rkmpc_bench.metrics.tracking_cost` (the cost every controller's closed
loop is scored with), so ``oracle_cost`` is the benchmark's yardstick for
``cost_regret``. The NLP imposes ``P x_t - q <= 0`` when ``v* <= -tau`` (a
safe path with room: the oracle path is then safe, up to IPOPT's bound
relaxation of about ``1e-8``) and ``max(v*, 0) + tau / 2`` otherwise (the
feasible set is thin; the other half of ``tau`` absorbs the gap between the
NLP's states and the re-simulated ones).

**Transcription.** CasADi + IPOPT (MUMPS), multiple shooting. With
``shooting="substeps"`` (the default) every integration substep of the
model is a shooting node, ``x_{k,j} = substep(x_{k,j-1}, u_k, p_k)`` for
``j = 1..substeps``, with the stage parameters ``p_k =
model.stage_parameters(k)`` of control step ``k`` (drift and deterministic
disturbance included); with ``shooting="steps"`` only the control-step
states are nodes, ``x_{k+1} = step(x_k, u_k, p_k)`` (smaller NLPs for big
models, e.g. the quadrotor; the same optimum, a harder problem for IPOPT).

**Multi-start (stage 1).** The epigraph problem is non-convex; IPOPT is run
from each of these input sequences, the state nodes initialised by the numpy
rollout of the sequence (duplicates of an earlier start are skipped):

``zero``
    ``u_t = 0`` (clipped to the box);
``centre``
    ``u_t`` = the centre of the action box (skipped when equal to ``zero``);
``low``, ``high``
    ``u_t`` = ``action_low`` / ``action_high`` for the whole episode;
``random<i>`` (``i < n_random``)
    i.i.d. uniform on the action box, ``numpy.random.default_rng([seed, i])``;
``bangbang<i>`` (``i < n_bangbang``)
    random corners of the action box, each held for a geometric number of
    steps (mean 8), ``default_rng([seed, 1000 + i])``;
``single_shooting``
    the stage-1 problem solved first in single shooting (the inputs and ``s``
    the only variables, IPOPT with a limited-memory Hessian, from ``zero``),
    its inputs then polished in multiple shooting.

``starts`` (a subset of :data:`START_KINDS`) chooses the kinds; by default all
(ties go to the earlier start), except that :func:`certify_experiment` gives
a model with ``exact=False`` only :data:`APPROXIMATE_MODEL_STARTS`.

**Verification.** Nothing is taken from the NLP on trust. Every start's
inputs are clipped to the box and re-simulated with the numpy model
(:meth:`TrueModel.rollout`, which reproduces ``env.step`` bit for bit for an
exact model); the start whose *re-simulated* worst violation is lowest wins,
and that re-simulated value is the reported ``min_violation`` (``v*``). It
is therefore achieved by the reported inputs ``inputs_violation``: applied
to the env with ``env.step`` they give exactly this worst violation. Stage 2
is re-simulated the same way; its inputs are accepted only if their
re-simulated worst violation is ``<= max(v*, 0) + tau``, else the stage-1
inputs stand in (``status_cost`` says so). IPOPT may stop with path
constraints violated by up to its ``constr_viol_tol`` (``1e-4`` by default,
more than ``tau``); a stage 2 rejected for that is solved once more from its
own answer with the bound tightened by twice the excess (never beyond the
middle of the room ``v*`` leaves), and accepted if that passes.
``oracle_cost`` and ``oracle_final_error = ||x_T - x_ref||`` are the
re-simulated figures.

**What is proved and what is not.** ``safe_feasible`` is a proof by
construction (for an exact model): the inputs exist and are stored.
``v* > 0`` (``unavoidable``) is the outcome of a local, multi-start search:
the true minimum can only be lower than ``v*`` if every start missed its
basin. The same holds for ``oracle_cost`` (an achieved cost, an upper
bound on the true optimum).

:func:`certify_experiment` certifies every scenario of an experiment (with an
on-disk cache) and :func:`write_scenarios` writes the table
(``scenarios.csv``) and the input sequences (``certificates.json``).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .config import make_env
from .io import jsonable, write_csv_atomic, write_text_atomic
from .metrics import tracking_cost

__all__ = [
    "CERTIFY_VERSION",
    "STAGE2_TOL",
    "START_KINDS",
    "APPROXIMATE_MODEL_STARTS",
    "SCENARIO_COLUMNS",
    "Certificate",
    "StartResult",
    "certify_scenario",
    "certify_experiment",
    "write_scenarios",
    "read_certificates",
    "default_cache_dir",
    "worst_violation",
]

#: Version of the certificate computation; part of every cache key (bump it when results change).
CERTIFY_VERSION = 3   # 3: stage 2 retried once at a tightened bound when IPOPT overshoots it

#: Stage-2 tolerance ``tau`` on the worst violation (units of ``P x - q``): accepted stage-2 paths
#: satisfy ``max_t max_i (P x_t - q)_i <= max(v*, 0) + tau`` on re-simulation.
STAGE2_TOL = 1e-6

#: The kinds of stage-1 start (module docstring), all used by default.
START_KINDS = ("zero", "centre", "low", "high", "random", "bangbang", "single_shooting")

#: Stage-1 starts :func:`certify_experiment` uses for a model with ``exact=False`` (unless told otherwise).
APPROXIMATE_MODEL_STARTS = ("zero", "centre", "high", "single_shooting")

#: Above this many state unknowns (``T * substeps * n``) ``shooting="auto"`` shoots at control steps.
AUTO_SUBSTEP_LIMIT = 20_000

#: Columns of ``scenarios.csv`` (in this order; the DataFrame of :func:`certify_experiment` also has
#: the object column ``certificate``, which :func:`write_scenarios` writes to ``certificates.json``).
SCENARIO_COLUMNS = (
    "env", "scenario", "min_violation", "safe_feasible", "unavoidable", "margin", "oracle_cost",
    "oracle_final_error", "oracle_violation", "violation_bound", "status_violation", "status_cost",
    "solve_time_s", "solve_time_violation_s", "solve_time_cost_s", "starts", "best_start", "model_exact",
    "model_unmodelled", "model", "shooting", "steps", "nlp_violation", "cached", "cache_key",
)

_SHOOTING = ("substeps", "steps")

_IPOPT_DEFAULTS = {
    "tol": 1e-9,
    "acceptable_tol": 1e-6,
    "max_iter": 1000,
    "print_level": 0,
    "sb": "yes",
}

_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


# --------------------------------------------------------------------------- results


@dataclass
class StartResult:
    """One stage-1 start: its name, IPOPT's return status, the NLP's ``s``, the re-simulated worst
    violation of its (clipped) inputs and the wall time of its solve in seconds."""

    name: str
    status: str
    nlp_value: float
    violation: float
    time_s: float


@dataclass
class Certificate:
    """What one scenario allows under the true model (see the module docstring).

    Attributes
    ----------
    min_violation : float
        ``v*``: the re-simulated (numpy :meth:`TrueModel.rollout`) worst violation
        ``max_{t=1..T} max_i (P x_t - q)_i`` of the stage-1 inputs, units of ``P x - q``.
        ``-inf`` when the task has no state constraint.
    nlp_violation : float
        The stage-1 NLP's own ``s`` at the winning start (for comparison only).
    safe_feasible, unavoidable : bool
        ``v* <= 0`` and ``v* > 0``.
    margin : float
        ``-v*``: distance a safe path keeps from the nearest bound (negative when unavoidable).
    inputs_violation : ndarray, shape (T, m)
        The stage-1 inputs (actions, clipped to the box).
    states_violation : ndarray, shape (T + 1, n)
        Their re-simulated states ``x_0..x_T``.
    violation_bound : float
        ``max(v*, 0) + STAGE2_TOL``, the bound stage 2 must respect.
    oracle_cost : float
        Re-simulated :func:`rkmpc_bench.metrics.tracking_cost` of ``inputs`` (dimensionless, as ``J``).
    oracle_final_error : float
        ``||x_T - target||`` (Euclidean, state units) of the stage-2 path.
    oracle_violation : float
        Re-simulated worst violation of the stage-2 path (``<= violation_bound``).
    inputs, states : ndarray
        Stage-2 inputs ``(T, m)`` and re-simulated states ``(T + 1, n)``.
    status_violation, status_cost : str
        IPOPT's return status of the winning stage-1 start and of the stage-2 solve
        (``"stage-1 inputs (...)"`` when the stage-2 answer was rejected or not better).
    solve_time_violation_s, solve_time_cost_s, solve_time_s : float
        Wall times in seconds: all stage-1 solves (NLP construction included), stage 2, total.
    starts : int
        Stage-1 starts solved; ``best_start`` names the winner; ``start_results`` lists them all.
    x0, target : ndarray
        Initial state and target (state units).
    steps, shooting, model, model_exact, model_unmodelled
        ``T``, the transcription, and the model's ``name``, ``exact`` and ``unmodelled``.
    """

    min_violation: float
    nlp_violation: float
    safe_feasible: bool
    unavoidable: bool
    margin: float
    inputs_violation: np.ndarray
    states_violation: np.ndarray
    violation_bound: float
    oracle_cost: float
    oracle_final_error: float
    oracle_violation: float
    inputs: np.ndarray
    states: np.ndarray
    status_violation: str
    status_cost: str
    solve_time_violation_s: float
    solve_time_cost_s: float
    solve_time_s: float
    starts: int
    best_start: str
    start_results: list = field(default_factory=list)
    x0: np.ndarray = None
    target: np.ndarray = None
    steps: int = 0
    shooting: str = "substeps"
    model: str = ""
    model_exact: bool = True
    model_unmodelled: tuple = ()

    _ARRAYS = ("inputs_violation", "states_violation", "inputs", "states", "x0", "target")

    def row(self) -> dict:
        """The scalar fields, as in ``scenarios.csv`` (``model_unmodelled`` joined by ``;``)."""
        return {
            "min_violation": self.min_violation,
            "safe_feasible": self.safe_feasible,
            "unavoidable": self.unavoidable,
            "margin": self.margin,
            "oracle_cost": self.oracle_cost,
            "oracle_final_error": self.oracle_final_error,
            "oracle_violation": self.oracle_violation,
            "violation_bound": self.violation_bound,
            "status_violation": self.status_violation,
            "status_cost": self.status_cost,
            "solve_time_s": self.solve_time_s,
            "solve_time_violation_s": self.solve_time_violation_s,
            "solve_time_cost_s": self.solve_time_cost_s,
            "starts": self.starts,
            "best_start": self.best_start,
            "model_exact": self.model_exact,
            "model_unmodelled": ";".join(self.model_unmodelled),
            "model": self.model,
            "shooting": self.shooting,
            "steps": self.steps,
            "nlp_violation": self.nlp_violation,
        }

    def to_dict(self) -> dict:
        """Plain data (lists, floats, strings) that :meth:`from_dict` turns back into this certificate."""
        d = asdict(self)
        for key in self._ARRAYS:
            d[key] = None if d[key] is None else np.asarray(d[key], dtype=float).tolist()
        d["model_unmodelled"] = list(self.model_unmodelled)
        d["start_results"] = [asdict(s) if isinstance(s, StartResult) else dict(s) for s in self.start_results]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Certificate":
        """The inverse of :meth:`to_dict` (``ValueError`` on a missing field)."""
        d = dict(d)
        try:
            for key in cls._ARRAYS:
                d[key] = None if d[key] is None else np.asarray(d[key], dtype=float)
            d["model_unmodelled"] = tuple(d["model_unmodelled"])
            d["start_results"] = [StartResult(**s) for s in d["start_results"]]
            return cls(**d)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"certificate: malformed record ({exc})") from exc


# --------------------------------------------------------------------------- numpy side


def worst_violation(P, q, X) -> float:
    """``max_{t=1..T} max_i (P x_t - q)_i`` over the states ``X = x_0..x_T`` (``x_0`` excluded).

    ``inf`` if a state is non-finite, ``-inf`` if ``P`` has no row or ``T = 0``.
    """
    P = np.asarray(P, dtype=float)
    X = np.asarray(X, dtype=float)
    if P.shape[0] == 0 or X.shape[0] < 2:
        return -math.inf
    if not np.all(np.isfinite(X[1:])):
        return math.inf
    return float((X[1:] @ P.T - np.asarray(q, dtype=float)).max())


def _substep_states(model, x0, U) -> np.ndarray:
    """States after every substep, shape ``(T, substeps, n)``, by the numpy model (as :meth:`TrueModel.step`)."""
    T = U.shape[0]
    out = np.empty((T, model.substeps, model.n))
    x = np.asarray(x0, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(T):
            p = model.stage_parameters(k)
            u = model.clip(U[k])
            for j in range(model.substeps):
                x = np.asarray(model.substep(x, u, p), dtype=np.float64)
                out[k, j] = x
    return out


def _finite_guess(a: np.ndarray, bound: float = 1e6) -> np.ndarray:
    """An initial guess with non-finite entries replaced (a diverged rollout must not reach IPOPT)."""
    return np.clip(np.nan_to_num(a, nan=0.0, posinf=bound, neginf=-bound), -bound, bound)


def _start_sequences(model, T: int, seed: int, n_random: int, n_bangbang: int,
                     kinds=START_KINDS) -> list[tuple[str, np.ndarray]]:
    """The named stage-1 starts of the module docstring of the given kinds (without ``single_shooting``),
    duplicates dropped."""
    lo, hi = model.action_low, model.action_high
    m = model.m
    cands = [
        ("zero", np.tile(model.clip(np.zeros(m)), (T, 1))),
        ("centre", np.tile(0.5 * (lo + hi), (T, 1))),
        ("low", np.tile(lo, (T, 1))),
        ("high", np.tile(hi, (T, 1))),
    ]
    for i in range(n_random):
        rng = np.random.default_rng([seed, i])
        cands.append((f"random{i}", rng.uniform(lo, hi, size=(T, m))))
    for i in range(n_bangbang):
        rng = np.random.default_rng([seed, 1000 + i])
        U = np.empty((T, m))
        t = 0
        while t < T:
            hold = int(rng.geometric(1.0 / 8.0))
            corner = np.where(rng.random(m) < 0.5, lo, hi)
            U[t:t + hold] = corner
            t += hold
        cands.append((f"bangbang{i}", U))
    out: list[tuple[str, np.ndarray]] = []
    for name, U in cands:
        if name.rstrip("0123456789") not in kinds:
            continue
        if not any(np.array_equal(U, V) for _, V in out):
            out.append((name, U))
    return out


# --------------------------------------------------------------------------- the NLPs


class _Transcription:
    """Multiple-shooting transcription of one scenario (shared by the two stages)."""

    def __init__(self, model, P, q, H, g, x0, target, T, Q, R, shooting, ipopt_options):
        import casadi as ca

        self.ca = ca
        self.model, self.T, self.shooting = model, T, shooting
        self.P, self.q, self.x0, self.target = P, q, x0, target
        n, m = model.n, model.m
        self.n, self.m = n, m
        self.S = model.substeps if shooting == "substeps" else 1
        p0 = np.asarray(model.stage_parameters(0), dtype=float).ravel()
        xs, us, ps = ca.SX.sym("x", n), ca.SX.sym("u", m), ca.SX.sym("p", p0.size)
        body = model.substep_casadi(xs, us, ps) if shooting == "substeps" else model.step_casadi(xs, us, ps)
        F = ca.Function("F", [xs, us, ps], [ca.vertcat(body)])
        self.F_step = ca.Function("step", [xs, us, ps], [ca.vertcat(model.step_casadi(xs, us, ps))])

        # Keep only the rows of H u <= g that the action box does not already imply.
        lo, hi = model.action_low, model.action_high
        keep = [r for r in range(H.shape[0])
                if np.sum(np.maximum(H[r] * lo, H[r] * hi)) > g[r] + 1e-12]
        self.H, self.g = H[keep], g[keep]

        # Decision vector: per control step k, u_k then the S node states of step k.
        U = ca.SX.sym("U", m, T)
        X = ca.SX.sym("X", n, T * self.S)
        blocks, dyn = [], []
        xprev = ca.DM(x0)
        ends = []
        for k in range(T):
            pk = ca.DM(np.asarray(model.stage_parameters(k), dtype=float).ravel())
            blocks.append(U[:, k])
            for j in range(self.S):
                xn = X[:, k * self.S + j]
                blocks.append(xn)
                dyn.append(xn - F(xprev, U[:, k], pk))
                xprev = xn
            ends.append(xprev)
        self.w = ca.vertcat(*blocks)
        self.nw = self.w.shape[0]
        self.U, self.X = U, X
        self.dyn = ca.vertcat(*dyn)
        Xend = ca.horzcat(*ends)                     # n x T: x_1..x_T
        self.path = ca.vec(ca.DM(P) @ Xend - ca.repmat(ca.DM(q), 1, T)) if P.shape[0] else ca.SX(0, 1)
        self.inputs = ca.vec(ca.DM(self.H) @ U - ca.repmat(ca.DM(self.g), 1, T)) if self.H.shape[0] else ca.SX(0, 1)
        E = Xend - ca.repmat(ca.DM(target), 1, T)
        self.J = ca.sum2(ca.sum1(E * (ca.DM(Q) @ E))) + ca.sum2(ca.sum1(U * (ca.DM(R) @ U)))
        lbw = np.full(self.nw, -np.inf)
        ubw = np.full(self.nw, np.inf)
        stride = m + self.S * n
        for k in range(T):
            lbw[k * stride:k * stride + m] = lo
            ubw[k * stride:k * stride + m] = hi
        self.lbw, self.ubw = lbw, ubw
        self.stride = stride
        self.opts = {"ipopt": {**_IPOPT_DEFAULTS, **(ipopt_options or {})}, "print_time": False}
        # One NLP for both stages (one symbolic construction): x = [w; s], parameters (a, b),
        # f = a s + b J, g = [dynamics; P x_t - q - s; H u_t - g]. Stage 1: (a, b) = (1, 0), s free;
        # stage 2: (a, b) = (0, 1), s fixed (lbx = ubx) at the violation bound.
        s, ab = ca.SX.sym("s"), ca.SX.sym("ab", 2)
        g_all = ca.vertcat(self.dyn, self.path - s, self.inputs)
        self.solver = ca.nlpsol("certificate", "ipopt",
                                {"x": ca.vertcat(self.w, s), "p": ab, "f": ab[0] * s + ab[1] * self.J, "g": g_all},
                                self.opts)
        nd, npth, nin = self.dyn.shape[0], self.path.shape[0], self.inputs.shape[0]
        self.lbg = np.concatenate([np.zeros(nd), np.full(npth + nin, -np.inf)])
        self.ubg = np.zeros(nd + npth + nin)

    # -- packing

    def pack(self, U: np.ndarray) -> tuple[np.ndarray, float]:
        """Decision vector (without ``s``) from inputs ``U`` (T, m), the state nodes from the numpy
        rollout, and that rollout's worst violation (clipped to ``+-1e6``, a start value for ``s``)."""
        U = np.clip(U, self.model.action_low, self.model.action_high)
        if self.shooting == "substeps":
            Xn = _substep_states(self.model, self.x0, U)              # (T, S, n)
        else:
            Xn = self.model.rollout(self.x0, U)[1:, None, :]         # (T, 1, n)
        v = worst_violation(self.P, self.q, np.vstack([self.x0, Xn[:, -1, :]]))
        Xn = _finite_guess(Xn)
        w = np.concatenate([np.concatenate([U[k], Xn[k].ravel()]) for k in range(self.T)])
        return w, float(np.clip(v, -1e6, 1e6))

    def unpack_inputs(self, w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float).ravel()
        idx = np.arange(self.T)[:, None] * self.stride + np.arange(self.m)[None, :]
        return np.clip(w[idx], self.model.action_low, self.model.action_high)

    # -- stage 1

    def _solve(self, w0, s0, s_fixed, ab):
        t0 = time.perf_counter()
        lbs, ubs = (-np.inf, np.inf) if s_fixed is None else (s_fixed, s_fixed)
        sol = self.solver(x0=np.append(w0, s0), p=ab, lbx=np.append(self.lbw, lbs), ubx=np.append(self.ubw, ubs),
                          lbg=self.lbg, ubg=self.ubg)
        dt = time.perf_counter() - t0
        x = np.asarray(sol["x"]).ravel()
        return self.unpack_inputs(x[:-1]), float(x[-1]), float(sol["f"]), self.solver.stats()["return_status"], dt

    def solve_violation(self, U0: np.ndarray):
        """Stage 1 from inputs ``U0``: returns ``(U, s, status, seconds)``."""
        w0, s0 = self.pack(U0)
        U, s, _, status, dt = self._solve(w0, s0, None, [1.0, 0.0])
        return U, s, status, dt

    def single_shooting_violation(self, U0: np.ndarray, max_iter: int = 300):
        """Stage 1 in single shooting (inputs and ``s`` only, limited-memory Hessian): ``(U, status, seconds)``."""
        ca = self.ca
        T, m = self.T, self.m
        Usym = ca.MX.sym("U", m, T)
        s = ca.MX.sym("s")
        x = ca.DM(self.x0)
        rows = []
        for k in range(T):
            pk = ca.DM(np.asarray(self.model.stage_parameters(k), dtype=float).ravel())
            x = self.F_step(x, Usym[:, k], pk)
            if self.P.shape[0]:
                rows.append(ca.DM(self.P) @ x - ca.DM(self.q) - s)
            if self.H.shape[0]:
                rows.append(ca.DM(self.H) @ Usym[:, k] - ca.DM(self.g))
        g = ca.vertcat(*rows)
        opts = {"ipopt": {**self.opts["ipopt"], "hessian_approximation": "limited-memory", "max_iter": max_iter},
                "print_time": False}
        solver = ca.nlpsol("stage1_single", "ipopt", {"x": ca.vertcat(ca.vec(Usym), s), "f": s, "g": g}, opts)
        U0 = np.clip(U0, self.model.action_low, self.model.action_high)
        s0 = float(np.clip(worst_violation(self.P, self.q, self.model.rollout(self.x0, U0)), -1e6, 1e6))
        lbx = np.append(np.tile(self.model.action_low, T), -np.inf)
        ubx = np.append(np.tile(self.model.action_high, T), np.inf)
        t0 = time.perf_counter()
        sol = solver(x0=np.append(U0.ravel(), s0), lbx=lbx, ubx=ubx, lbg=-np.inf, ubg=0.0)
        dt = time.perf_counter() - t0
        x = np.asarray(sol["x"]).ravel()
        U = np.clip(x[:-1].reshape(T, m), self.model.action_low, self.model.action_high)
        return U, solver.stats()["return_status"], dt

    # -- stage 2

    def solve_cost(self, U0: np.ndarray, bound: float):
        """Stage 2 from inputs ``U0`` with ``P x_t - q <= bound``: returns ``(U, J_nlp, status, seconds)``."""
        bound = float(bound) if math.isfinite(bound) else 0.0    # no state constraint: s is idle
        U, _, J, status, dt = self._solve(self.pack(U0)[0], bound, bound, [0.0, 1.0])
        return U, J, status, dt


# --------------------------------------------------------------------------- validation


def _nonneg_int(value, name: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _matrix(value, shape, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a {shape[0]}x{shape[1]} matrix of numbers, got {value!r}") from exc
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape} ({value!r})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: entries must be finite, got {value!r}")
    return arr


# --------------------------------------------------------------------------- one scenario


def certify_scenario(model, task, x0, steps, Q, R, *, shooting: str = "substeps", seed: int = 0,
                     n_random: int = 2, n_bangbang: int = 2, starts=START_KINDS,
                     stage2_tol: float = STAGE2_TOL, ipopt_options: dict | None = None) -> Certificate:
    """Certify one scenario: the least worst violation ``v*`` and the least tracking cost within it.

    The two problems, the starts and the verification are those of the module
    docstring.

    Parameters
    ----------
    model : TrueModel
        The env's true model (:func:`rkmpc_bench.true_model.true_model_of` right after the
        scenario's ``reset``, so its stage parameters count control steps from 0).
    task : Task
        The env's task: state constraints ``P x <= q``, input constraints ``H u <= g``
        (action units) and ``target`` (state units).
    x0 : array_like, shape (n,)
        Initial (true) state.
    steps : int
        ``T``, the number of control steps (the experiment's ``episode_steps``), ``>= 1``.
    Q, R : array_like
        Weights of :func:`rkmpc_bench.metrics.tracking_cost`, ``(n, n)`` and ``(m, m)``.
    shooting : {"substeps", "steps"}
        Shooting nodes at every integration substep, or only at the control steps.
    seed : int
        Seed of the random and bang-bang starts.
    n_random, n_bangbang : int
        How many random / bang-bang starts.
    starts : sequence of str
        The kinds of stage-1 start to use, a non-empty subset of :data:`START_KINDS` (all by
        default). The ``zero`` input seeds ``single_shooting`` whether or not it is itself a start.
    stage2_tol : float
        ``tau`` (units of ``P x - q``), ``>= 0``.
    ipopt_options : dict, optional
        IPOPT options over the defaults (``tol=1e-9``, ``max_iter=1000``, silent).

    Returns
    -------
    Certificate

    Raises
    ------
    ValueError
        Naming the field and value, for a bad ``steps``, ``x0``, ``Q``, ``R``, ``shooting``,
        ``seed``, ``n_random``, ``n_bangbang``, ``starts``, ``stage2_tol`` or an input box with
        ``action_low > action_high``.
    """
    t_start = time.perf_counter()
    T = _nonneg_int(steps, "steps", minimum=1)
    if shooting not in _SHOOTING:
        raise ValueError(f"shooting: expected one of {list(_SHOOTING)}, got {shooting!r}")
    seed = _nonneg_int(seed, "seed")
    n_random = _nonneg_int(n_random, "n_random")
    n_bangbang = _nonneg_int(n_bangbang, "n_bangbang")
    if isinstance(starts, str) or not all(isinstance(k, str) for k in starts) or not set(starts) <= set(START_KINDS):
        raise ValueError(f"starts: expected a subset of {list(START_KINDS)}, got {starts!r}")
    kinds = tuple(starts)
    if isinstance(stage2_tol, bool) or not isinstance(stage2_tol, (int, float)) or not (0 <= stage2_tol < math.inf):
        raise ValueError(f"stage2_tol: expected a finite number >= 0, got {stage2_tol!r}")
    n, m = model.n, model.m
    for attr in ("P", "q", "H", "g", "target"):
        if not hasattr(task, attr):
            raise ValueError(f"task: expected a Task with P, q, H, g and target, got {type(task).__name__} "
                             f"without {attr!r}")
    x0 = _matrix(x0, (n,), "x0")
    Q = _matrix(Q, (n, n), "Q")
    R = _matrix(R, (m, m), "R")
    lo, hi = np.asarray(model.action_low, float), np.asarray(model.action_high, float)
    if np.any(lo > hi):
        raise ValueError(f"action_low: {lo.tolist()} exceeds action_high {hi.tolist()}")
    P = np.asarray(task.P, dtype=float).reshape(-1, n)
    q = np.asarray(task.q, dtype=float).ravel()
    H = np.asarray(task.H, dtype=float).reshape(-1, m)
    g = np.asarray(task.g, dtype=float).ravel()
    target = np.asarray(task.target, dtype=float).ravel()

    tr = _Transcription(model, P, q, H, g, x0, target, T, Q, R, shooting, ipopt_options)
    rollout = lambda U: model.rollout(x0, U)  # noqa: E731

    # ---- stage 1
    results: list[StartResult] = []
    best = None                                       # (violation, U, s_nlp, status, name)
    if P.shape[0] == 0:
        status1 = "no state constraints"
        U_best = np.tile(model.clip(np.zeros(m)), (T, 1))
        v_star, s_best, best_name = -math.inf, -math.inf, ""
    else:
        seqs = _start_sequences(model, T, seed, n_random, n_bangbang, kinds)
        if "single_shooting" in kinds:
            U_ss, st_ss, dt_ss = tr.single_shooting_violation(np.tile(model.clip(np.zeros(m)), (T, 1)))
            seqs.append(("single_shooting", U_ss))
        if not seqs:
            raise ValueError(f"starts: no start left (starts={starts!r}, n_random={n_random}, n_bangbang={n_bangbang})")
        for name, U0 in seqs:
            U, s_nlp, status, dt = tr.solve_violation(U0)
            if name == "single_shooting":
                status, dt = f"{status} (single shooting: {st_ss})", dt + dt_ss
            v = worst_violation(P, q, rollout(U))
            results.append(StartResult(name, status, s_nlp, v, dt))
            if best is None or v < best[0]:
                best = (v, U, s_nlp, status, name)
        v_star, U_best, s_best, status1, best_name = best
    t_stage1 = time.perf_counter() - t_start
    X_best = rollout(U_best)

    # ---- stage 2
    t2 = time.perf_counter()
    bound = max(v_star, 0.0) + stage2_tol
    if not math.isfinite(v_star):
        nlp_bound = math.inf
    elif v_star <= -stage2_tol:                      # a safe path with room: ask for a safe oracle path
        nlp_bound = 0.0
    else:
        nlp_bound = max(v_star, 0.0) + 0.5 * stage2_tol
    if not math.isfinite(v_star) and v_star > 0:     # diverged everywhere: nothing to bound
        U2, status2 = U_best, "skipped (v* is inf)"
    else:
        U2, _, st, _ = tr.solve_cost(U_best, nlp_bound)
        X2 = rollout(U2)
        v2 = worst_violation(P, q, X2)
        if not (v2 <= bound) and math.isfinite(v2) and v_star < nlp_bound:
            # IPOPT stops with path constraints violated by up to its constr_viol_tol (1e-4 by default), more
            # than tau: once, ask again for a bound tightened by twice the excess found, never past the middle
            # of the room a path with v* leaves (so a feasible bound; measured: the quadrotor's speed limit,
            # 3.2e-5 above the bound at the first solve)
            tight = max(nlp_bound - 2.0 * (v2 - nlp_bound), 0.5 * (nlp_bound + v_star))
            U3, _, st3, _ = tr.solve_cost(U2, tight)
            X3 = rollout(U3)
            v3 = worst_violation(P, q, X3)
            if v3 <= bound:
                U2, X2, v2, st = U3, X3, v3, f"{st3} (retried at bound {tight:.3g})"
        J2 = tracking_cost(X2, U2, target, Q, R)
        J1 = tracking_cost(X_best, U_best, target, Q, R)
        if not (v2 <= bound):
            U2, status2 = U_best, f"stage-1 inputs (stage 2 {st}: re-simulated violation {v2:.3g} > bound {bound:.3g})"
        elif not (J2 <= J1):
            U2, status2 = U_best, f"stage-1 inputs (stage 2 {st}: cost {J2:.6g} not below stage 1's {J1:.6g})"
        else:
            status2 = st
    X2 = rollout(U2)
    t_stage2 = time.perf_counter() - t2

    return Certificate(
        min_violation=float(v_star),
        nlp_violation=float(s_best),
        safe_feasible=bool(v_star <= 0),
        unavoidable=bool(v_star > 0),
        margin=float(-v_star),
        inputs_violation=U_best,
        states_violation=X_best,
        violation_bound=float(bound),
        oracle_cost=tracking_cost(X2, U2, target, Q, R),
        oracle_final_error=float(np.linalg.norm(X2[-1] - target)),
        oracle_violation=worst_violation(P, q, X2),
        inputs=U2,
        states=X2,
        status_violation=str(status1),
        status_cost=str(status2),
        solve_time_violation_s=float(t_stage1),
        solve_time_cost_s=float(t_stage2),
        solve_time_s=float(time.perf_counter() - t_start),
        starts=len(results),
        best_start=best_name,
        start_results=results,
        x0=x0.copy(),
        target=target.copy(),
        steps=T,
        shooting=shooting,
        model=str(model.name),
        model_exact=bool(model.exact),
        model_unmodelled=tuple(model.unmodelled),
    )


# --------------------------------------------------------------------------- experiments, cache, files


def default_cache_dir() -> Path:
    """The certificate cache folder: ``$RKMPC_BENCH_CACHE`` if set, else ``~/.cache/rkmpc_bench/certificates``."""
    env = os.environ.get("RKMPC_BENCH_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "rkmpc_bench" / "certificates"


def _cache_key(exp, sc, model, task, x0, Q, R, shooting, options) -> str:
    """SHA-256 (hex, first 32 digits) of everything that determines a certificate.

    Env id, merged env kwargs, the scenario's declared initial state and target and the
    actual ``x0`` and target after ``reset(seed=0)``, ``episode_steps``, ``Q``, ``R``, the
    task's ``P, q, H, g``, the model's ``name`` and ``info``, the transcription, the
    :func:`certify_scenario` options and :data:`CERTIFY_VERSION`.
    """
    record = {
        "version": CERTIFY_VERSION,
        "env_id": exp.env.id,
        "env_kwargs": {**exp.env.kwargs, **sc.env_kwargs},
        "initial_state": sc.initial_state,
        "target": sc.target,
        "x0": np.asarray(x0, dtype=float),
        "target_actual": np.asarray(task.target, dtype=float),
        "episode_steps": exp.episode_steps,
        "Q": Q, "R": R,
        "P": np.asarray(task.P, dtype=float), "q": np.asarray(task.q, dtype=float),
        "H": np.asarray(task.H, dtype=float), "g": np.asarray(task.g, dtype=float),
        "model": model.name, "model_info": model.info,
        "shooting": shooting,
        "options": options,
    }
    text = json.dumps(jsonable(record), sort_keys=True, allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:32]


def _empty_row(env_id: str, name: str, status: str) -> dict:
    row = {c: np.nan for c in SCENARIO_COLUMNS}
    row.update(env=env_id, scenario=name, status_violation=status, status_cost=status, safe_feasible=None,
               unavoidable=None, best_start="", model_exact=None, model_unmodelled="", model="", shooting="",
               steps=np.nan, cached=False, cache_key="", starts=0, certificate=None)
    return row


def _choose_shooting(shooting: str, model, T: int) -> str:
    if shooting == "auto":
        return "substeps" if T * model.substeps * model.n <= AUTO_SUBSTEP_LIMIT else "steps"
    if shooting not in _SHOOTING:
        raise ValueError(f"shooting: expected 'auto' or one of {list(_SHOOTING)}, got {shooting!r}")
    return shooting


def certify_experiment(exp, cache_dir=None, progress: bool = False, *, cache: bool = True,
                       shooting: str = "auto", scenarios=None, **options) -> pd.DataFrame:
    """Certify every scenario of an experiment: one row per scenario.

    For each scenario the env is made as the runner makes it
    (:func:`rkmpc_bench.config.make_env`), reset with ``seed=0`` and the
    scenario's options, and its true model (:func:`rkmpc_bench.true_model.true_model_of`),
    task, true initial state (``info["state"]``) and ``exp.cost.matrices(task)``
    go to :func:`certify_scenario` with ``steps = exp.episode_steps``.

    Parameters
    ----------
    exp : Experiment
    cache_dir : path, optional
        Cache folder (default :func:`default_cache_dir`). One JSON file per certificate,
        ``<key>.json``, the key a hash of what determines it (:func:`_cache_key`), written
        atomically; an unreadable file counts as a miss.
    progress : bool
        Show a progress bar (tqdm).
    cache : bool
        ``False``: neither read nor write the cache.
    shooting : {"auto", "substeps", "steps"}
        ``"auto"``: substeps unless ``T * substeps * n > AUTO_SUBSTEP_LIMIT`` (then control steps).
    scenarios : list of str, optional
        Only these scenarios (by name), in the experiment's order.
    **options
        Passed to :func:`certify_scenario` (``seed``, ``n_random``, ``n_bangbang``,
        ``starts``, ``stage2_tol``, ``ipopt_options``); part of the cache key. Without
        ``starts``, a model with ``exact=False`` gets :data:`APPROXIMATE_MODEL_STARTS`: on the
        quadrotor (rigid-body model standing in for pybullet, 200 steps x 12 states, shot at
        control steps) the exploratory starts (``low``, ``random``, ``bangbang``) tumble the
        drone into the Euler angles' singularity, where IPOPT meets NaNs and each start costs
        minutes (over 7 min for the waypoint scenario), while ``zero``, ``high`` and
        ``single_shooting`` converge in seconds (about 45 s in all, some 30 s of it building
        the NLP; 2 shared cores).

    Returns
    -------
    pandas.DataFrame
        The columns :data:`SCENARIO_COLUMNS` (``cached`` says whether the row came from the
        cache; its solve times are those of the original computation) and ``certificate`` (the :class:`Certificate`, ``None`` when there is none).
        An env without a true model gives a row with status ``"no true model"`` and NaNs; a
        certificate that raises gives a row with status ``"error: ..."``. Neither is cached.

    Raises
    ------
    ValueError
        For an unknown scenario name in ``scenarios``, a bad ``shooting`` or a bad option.
    """
    from .true_model import true_model_of

    allowed = {"seed", "n_random", "n_bangbang", "starts", "stage2_tol", "ipopt_options"}
    for key in options:
        if key not in allowed:
            raise ValueError(f"options: unknown option {key!r} (value {options[key]!r}); allowed: {sorted(allowed)}")
    if shooting != "auto" and shooting not in _SHOOTING:
        raise ValueError(f"shooting: expected 'auto' or one of {list(_SHOOTING)}, got {shooting!r}")
    chosen = list(exp.scenarios)
    if scenarios is not None:
        if isinstance(scenarios, str):
            scenarios = [scenarios]
        names = [s.name for s in exp.scenarios]
        for name in scenarios:
            if name not in names:
                raise ValueError(f"scenarios: unknown scenario {name!r}; the experiment has {names}")
        chosen = [s for s in exp.scenarios if s.name in set(scenarios)]
    folder = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()

    rows = []
    iterator = chosen
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(chosen, desc=f"certify {exp.name}", unit="scenario")
    for sc in iterator:
        env = make_env(exp, sc)
        try:
            obs, info = env.reset(seed=0, options=sc.reset_options())
            model = true_model_of(env)
            if model is None:
                rows.append(_empty_row(exp.env.id, sc.name, "no true model"))
                continue
            task = env.get_wrapper_attr("task")
            x0 = np.asarray(info.get("state", obs), dtype=float)
            Q, R = exp.cost.matrices(task)
            mode = _choose_shooting(shooting, model, exp.episode_steps)
            opts = dict(options)
            if "starts" not in opts and not model.exact:
                opts["starts"] = APPROXIMATE_MODEL_STARTS
            key = _cache_key(exp, sc, model, task, x0, Q, R, mode, opts)
            path = folder / f"{key}.json"
            cert, hit = None, False
            if cache and path.exists():
                try:
                    cert = Certificate.from_dict(json.loads(path.read_text()))
                    hit = True
                except (OSError, ValueError):
                    cert = None
            if cert is None:
                try:
                    cert = certify_scenario(model, task, x0, exp.episode_steps, Q, R, shooting=mode, **opts)
                except Exception as exc:  # recorded, not fatal (failures are data)
                    row = _empty_row(exp.env.id, sc.name, f"error: {type(exc).__name__}: {exc}")
                    row.update(model=model.name, model_exact=bool(model.exact),
                               model_unmodelled=";".join(model.unmodelled), shooting=mode, cache_key=key)
                    rows.append(row)
                    continue
                if cache:
                    write_text_atomic(path, json.dumps(cert.to_dict()) + "\n")
            row = {"env": exp.env.id, "scenario": sc.name, **cert.row(), "cached": hit, "cache_key": key,
                   "certificate": cert}
            rows.append(row)
        finally:
            env.close()
    df = pd.DataFrame(rows, columns=list(SCENARIO_COLUMNS) + ["certificate"])
    return df


def write_scenarios(df: pd.DataFrame, out_dir) -> Path:
    """Write ``scenarios.csv`` and ``certificates.json`` into ``out_dir`` (atomically); return the CSV's path.

    ``scenarios.csv`` holds every column of ``df`` but ``certificate``; ``certificates.json``
    holds, per scenario with a certificate, ``env``, ``scenario`` and the whole
    :meth:`Certificate.to_dict` (the stage-1 and stage-2 input sequences and states
    included): ``{"version": CERTIFY_VERSION, "certificates": [...]}``. Read it back with
    :func:`read_certificates`.
    """
    out = Path(out_dir)
    table = df.drop(columns=["certificate"], errors="ignore")
    write_csv_atomic(table, out / "scenarios.csv")
    records = []
    if "certificate" in df:
        for _, row in df.iterrows():
            cert = row["certificate"]
            if isinstance(cert, Certificate):
                records.append({"env": row["env"], "scenario": row["scenario"], **cert.to_dict()})
    write_text_atomic(out / "certificates.json",
                      json.dumps({"version": CERTIFY_VERSION, "certificates": records}) + "\n")
    return out / "scenarios.csv"


def read_certificates(path) -> dict[str, Certificate]:
    """The certificates of a ``certificates.json`` (or of the folder holding it), by scenario name."""
    path = Path(path)
    if path.is_dir():
        path = path / "certificates.json"
    data = json.loads(path.read_text())
    out = {}
    for rec in data.get("certificates", []):
        rec = dict(rec)
        rec.pop("env", None)
        name = rec.pop("scenario")
        out[name] = Certificate.from_dict(rec)
    return out
