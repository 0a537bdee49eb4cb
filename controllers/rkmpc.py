"""Sound robust Koopman MPC (``rkmpc``): the controller the paper meant, built on what was measured.

What differs from RK-MPC as printed (``rkmpc-paper``), and why:

1. **A tight tube.** The back-offs come from the model's own response to an
   error entering the state rows (:mod:`rkmpc_bench.controllers.tube`,
   the analogue of Prop. 4 with its proof), not from the products
   ``(||A||_op + L)^t`` of (15b) that explode for every Hankel model
   (ERRATA 12). ``Gamma = W s`` with constant nonnegative ``W``: one DPP SOCP.
2. **A model that does not amplify.** ``ridge="auto"`` picks the smallest ridge
   with ``||A||_op <= 1.5`` and spectral radius ``<= 1.1``
   (:func:`rkmpc_bench.koopman.select_ridge`); ``A_norm``, the spectral radius
   and held-out 1-step / T-step prediction errors are reported per run.
3. **Error bounds, honestly labelled.** ``lipschitz``: ``"lower"`` (eq. (9), a
   lower bound, ERRATA 8), ``"scaled"`` (``lipschitz_factor`` times (9)),
   ``"validated"`` (leave-one-trajectory-out refits, out of sample; the
   part :class:`~rkmpc_bench.controllers.tube.LipschitzTube` holds ``L``,
   its online growth and the tube coefficients). Per run
   the **coverage** is logged: the share of closed-loop steps whose realised
   one-step model error lay within the bound used, ``||eps_x(z_t) - eps_0^sur||
   <= L ||z_t - z_0^tr||`` (the ``j = 0`` term of the tube).
4. **Online error data.** ``online="errors"``: every closed-loop transition's
   measured model error joins the pool from which the surrogate uncertainty
   ``eps^sur`` and the ball bound (8) are drawn, and (Lipschitz tube) ``L``
   becomes the (scaled) lower bound (9) over the enlarged pool, never below
   the offline value; the calibrated tube has no ``L``. ``online="refit"`` also refits ``(A_data, B_data)`` on all data by
   recursive least squares (exact: accumulated normal equations with the same
   ridge, no forgetting) and recomputes every pool error and the tube
   coefficients. The pool is reset to the offline data at every ``reset``.
   This update is its own part, :class:`rkmpc_bench.online.OnlineData`.
5. **Offset-free tracking.** Each step the steady state ``(Psi_st, u_st)`` of
   the target is recomputed from the current model with the last realised
   one-step residual as a constant-disturbance estimate
   (:func:`rkmpc_bench.koopman.steady_state`), and the input cost penalises
   ``u - u_st``, so model bias leaves no steady-state offset.
6. **Terminal set, optional.** ``terminal="ellipsoid"`` (see
   :mod:`rkmpc_bench.controllers.terminal`): a robust-invariant ellipsoid from
   an LMI solved once offline; the terminal constraint is tightened by the
   tube in the ellipsoid's norm. ``terminal="none"`` (default) omits it.
   The LMI certifies the set for the *offline* model and ``L``; after an
   online refit (or a larger ``L``) that certificate no longer applies: the
   constraint is still imposed, and each step records whether the certificate
   is current (``extra["terminal_certificate"]``; ``terminal_stale_steps`` per
   run). Re-solving the LMI online (25-60 s with SCS, ERRATA) is not done.
7. **Always an answer.** When the robust problem is infeasible, the
   problem of the next layer is solved, in the order given by
   ``fallback_layers``, and ``fallback`` names the layer that acted. Each
   layer is its own problem (emitted from numpy at every step by the layers
   part, :class:`~controllers.layers.TubeLayers` through
   :meth:`RobustKoopmanMPC.layer_data`, and built once in CVXPY, sharing the
   ``Parameter`` s, as the reference; a layer holds only the variables and
   constraints it needs: no slack variables pinned to zero, which an
   interior-point solver pays for in every iteration):

   ==============  ==========================================================
   ``""``          tube constraints hard at every step (the robust problem)
   ``tube-prefix`` the ``nominal`` plan if its next state keeps the one-step
                   tube; else tube constraints hard at the first ``K`` steps,
                   for the largest feasible ``K < T``, untightened after
                   (:meth:`RobustKoopmanMPC._solve_prefix`)
   ``soft-tube``   tube constraints hard at the first step, soft (exact L1
                   penalty) afterwards; untightened constraints hard
   ``elastic-tube`` tube constraints soft (exact L1 penalty) at every step;
                   untightened constraints hard: feasible wherever
                   ``nominal`` is
   ``nominal``     untightened constraints alone, hard (no tube)
   ``shifted-tube`` the previous plan shifted by one step, if its next state
                   keeps the one-step tube (no solve;
                   :meth:`RobustKoopmanMPC._shifted_keeps_tube`)
   ``soft``        untightened constraints soft (exact L1 penalty), no tube
   ``shifted``     the previous plan, shifted (base class)
   ``default``     the input set's Chebyshev centre (base class)
   ==============  ==========================================================

   The slack actually used is reported per step (``slack``). A tube layer
   that a cheap certificate proves infeasible (the back-offs of a box's two
   sides already exceed its width at the current distance to the data,
   :meth:`RobustKoopmanMPC._tube_infeasible`) is skipped without a solve;
   the layers that are QPs go to ``qp_solver`` (DAQP by default). Neither
   changes which layer answers or what it plans, only how long it takes.

   The default order is ``tube-prefix, nominal, shifted-tube, soft`` with
   the calibrated tube and ``nominal, soft`` with the Lipschitz tube. ``tube-prefix`` keeps
   the calibrated tube where the whole horizon cannot have it: an untightened
   plan that keeps the tube over each row's response delay acts as before (it
   is the ``nominal`` layer's answer; the one-step test when this layer was
   measured below, and since then wherever every delay is 1, as on Van der
   Pol: see the end of this item); one that would put its states at risk is
   replaced by the plan that keeps the tube for as many steps ahead as the
   model allows, and re-planning does the rest (neither step is
   ``certified``). Measured against ``nominal, soft`` on seeds 0-19 of the
   shipped configs (one-off runs; the committed comparison on unseen seeds is
   ``rkmpc-no-prefix`` in ``configs/conformal_variants*.yaml``): Van der Pol's
   violating runs 7/20 -> 1/20 (``regulate``) and 20/20 -> 0/20
   (``setpoint``), whose robust layers are infeasible in the first steps of a
   20-step horizon and whose untightened plans rode the bound; the Duffing
   paper and stress scenarios unchanged. Two rejected variants: the longest
   prefix always (without the one-step test first) was as safe on Van der
   Pol but took ``weak_actuator`` from 10/20 to 18/20 violating runs (max
   0.47 -> 0.68, reach 95% -> 85%), steering by a model wrong by several
   units outside its 30 samples; a fixed ``K`` (1 or 3) left Van der Pol at
   5/20 and 3-7/20.
   ``shifted-tube`` comes before ``soft`` because, when neither the tube
   nor the untightened constraints can be met under the current model, the
   ``soft`` layer steers by that model's long-range predictions where it has
   no data (in ``weak_actuator`` it drove full force away from the target
   for 17 steps, far from every bound, and the state swung past
   ``y_p <= 0.75``), while the previous plan was accepted one step earlier
   and is kept only while the one-step tube backs its next state
   (:meth:`RobustKoopmanMPC._shifted_keeps_tube`). Measured against
   ``tube-prefix, nominal, soft`` (the default until this version), every
   scenario of the shipped Duffing and Van der Pol configs and of
   ``configs/conformal_variants*.yaml`` (unseen seeds 100-119): the same runs
   bit for bit wherever the layer never answers (the paper cases, the random
   pairs, ``momentum_up``, ``target_near``, ``tight_box``, Van der Pol);
   ``weak_actuator`` 10/20 -> 4/20 violating runs on seeds 0-19 (max 0.47 ->
   0.46) and 10/20 -> 1/20 on seeds 100-119 (max 0.34 -> 0.051); ``plunge``'s
   excess violation on seeds 100-119 0.086 -> 0.0099, on seeds 0-19 the same
   (README, results).
   The order ``soft-tube, nominal,
   soft`` (the first layer keeping the tube's first step hard and the rest
   penalised) was measured worse on the paper's case 2 (seeds 0-5: 2 of 6 runs
   crossed ``y_p <= 0.75`` by up to 0.42, against none): penalising the tube
   makes the plan stay near the data, i.e. not brake, exactly when braking is
   what keeps the state safe (README, results). It stays available.

   **Each row tested over its response delay, the default**
   (``results/recovery``, README). A one-step test of ``tube-prefix`` (the
   default until this version, ``nominal_test_steps=1``) is myopic on a
   system whose inputs need several steps to act on a constraint row: the
   quadrotor's horizontal speed (motor commands -> body rates -> attitude ->
   acceleration). Under its speed limit
   (``configs/quadrotor_speed_limit.yaml``) the untightened plan passed that
   test while it accelerated towards the limit; when the test failed, braking
   within the tube was no longer possible (no prefix ``K >= 1`` feasible),
   the standalone ``nominal`` layer planned along the limit itself, and every
   run violated (by the model's one-step error, up to 0.018 m/s). Three
   options were measured against that (shipped and unseen seeds,
   ``configs/recovery*.yaml``, which pin the one-step test for the
   comparison):

   * ``nominal_test_steps = k``: the untightened plan passes only if its first
     ``k`` states keep the tube (:meth:`_tube_kept`);
   * ``prefix_search="longest"``: always the longest feasible prefix;
   * the ``elastic-tube`` layer in place of ``nominal`` after the prefix: the
     plan that violates the tube least (an exact L1 penalty at every step,
     the untightened constraints hard). Its violation is at most that of the
     untightened plan: both minimise over the same set, the elastic one
     ``J + rho v`` with ``J >= J_nominal`` (tested).

   ``nominal_test_steps=5`` made the speed-limit flights safe (0/10 violating
   runs, 91 % certified; 1/10 by 0.0008 m/s on unseen seeds) and left
   Duffing's violating runs as they were, but cut the reach of paper case 2
   from 100 % to 85 % (80 % unseen); ``3`` is in between. The longest prefix
   always took ``weak_actuator`` from 4/20 to 14/20 violating runs. The
   elastic layer alone, acting once the state was already at the limit,
   crashed one quadrotor run; behind the longest prefix it acts rarely.
   ``nominal_test_steps="auto"`` (default) tests each row over its own
   response delay (:func:`response_delays`: 1 where the input drives the
   constrained state, 5 on the quadrotor's horizontal speed; refreshed with
   every refit): it flew the quadrotor as ``5`` did and planned Duffing and
   Van der Pol as the one-step test did, step for step on the shipped and
   unseen seeds (``configs/recovery_auto*.yaml``), and every Duffing and Van
   der Pol folder of the suite was checked unchanged by it (README). Since
   every delay is at least 1, a plan it passes keeps at least the tube's
   first step on every row: it only withholds untightened plans that the
   one-step test would have let act (up to rounding: the two sum the same
   back-off in a different order). Its premise is that the model's input
   response says when the input reaches a row; where the model is wrong
   about that, the delay is too (it is not calibrated on data).

8. **Calibrated tubes, the default.** ``tube="conformal"`` (default)
   replaces the Lipschitz tube by back-offs calibrated on held-out multi-step
   residuals along the constraint rows, updated online by adaptive conformal
   inference (:mod:`rkmpc_bench.controllers.conformal`, which states the
   guarantees and what they rest on; the part
   :class:`~rkmpc_bench.controllers.conformal.CalibratedTube` decides the
   back-off values, the formulation here turns them into constraints). With ``conformal_shape="incremental"``
   (default) ``Gamma_{i,k} = c_hat sum_{j<k} G_{i,k-1-j} (delta0 + s_j)``
   grows with the plan's scaled distance ``s_j`` to the point where the
   disturbance estimate was measured; ``"response"`` gives every plan
   ``c_hat sigma_{i,k}``. Every layer is a QP. The update after a step
   (``observe``) makes the robust layer's matrix for the refreshed model and
   threshold, and its solver's factorisation of it (DAQP:
   :meth:`~.solvers.Solver.prepare`), so the act only passes the step's right
   sides and gradient to the solver. Steps whose robust layer acted
   with a calibrated tube are ``certified`` (not an episode's first step under
   the incremental shape: no residual has been realised yet). Measured
   against the Lipschitz tube (``tube="lipschitz"``, the default until then)
   on the paper's, the stress and the Van der Pol scenarios: fewer violating
   runs, back-offs that hold on the true system more often, and about half
   the time per step (README, calibrated tubes). ``terminal="ellipsoid"``
   needs the Lipschitz tube (its LMI certifies the set for that tube's ``L``).

   **Never trust an untrusted model.** ``untrusted="auto"`` (default): at
   fit, the model's held-out multi-step skill against persistence is measured
   (:func:`~.conformal.prediction_skill`, ``RMS(model) / RMS(x_{t+k} = x_t)``
   on refitted folds); a model whose ratio exceeds 1 predicts its own
   held-out data worse than doing nothing, and then none of its layers acts:
   every step applies the task's safe input, the input set's Chebyshev centre
   (``fallback="safe-default"``, status ``untrusted_model``; hover on the
   quadrotor). A trusted model behaves as ``"fallback"`` (the layers above).
   ``untrusted="safe-default"`` adds a per-step test instead: when an
   untightened layer answers and the one-step tube cannot keep its next state
   in the safe set, the safe input is applied.

   The safe input is declared by ``safe_default``: ``"auto"`` (default) the
   data-collection policy's controller when the data were collected around
   one (``data.policy: {controller: ...}``, e.g. ``pid-hover``; without its
   exploration noise; ``fallback="safe-policy"``), else the input set's
   Chebyshev centre (``"safe-default"``); ``"centre"`` always the centre. The
   policy is reset with every episode and called only at the steps it acts
   (a stateful policy's integrator sees only those steps). Neither is
   certified: the policy is whatever collected the data (a classical
   controller here, knowing nominal vehicle parameters), and the centre is
   an input, not a guarantee (on Duffing ``u = 0`` does not keep the state
   safe).

The training points of the surrogate are chosen per step as the pool points
nearest (in ``[Psi; u]``) to the previous plan shifted by one step (to the
nominal rollout under ``u_st`` when there is none). The tube bound holds for
*any* choice of data points; the choice only affects how tight it is, and
needs no extra solve (unlike (19) of the paper).

Nothing here is a worst-case guarantee: the Lipschitz tube holds only if
``L`` is a valid Lipschitz constant where the system goes, and the calibrated
tube promises a frequency under assumptions the closed loop does not meet
(:mod:`.conformal`). Both are estimates from data; the coverage column and
the runner's tube check on the true system say how often they held.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from rkmpc_bench.koopman import free_response, prediction_matrix, steady_state
from rkmpc_bench.online import ONLINE_MODES, RIDGE_RULES, OnlineData
from rkmpc_bench.validation import nonnegative_scalar

from .base import StepStats
from .distance import DISTANCES
from .mpc import KoopmanMPC, assign, matrix_sqrt
from .layers import TUBE_LAYERS, LayerNumbers, TubeLayers, largest_feasible, pair_certificate
from .solvers import QPData, SolverSettings
from .conformal import (CALIBRATION_SEGMENTS, CONFORMAL_SHAPES, ONLINE_SCORES, CalibratedTube, heldout_records,
                        prediction_skill, scaled_distance)
from .tube import LIPSCHITZ, LipschitzTube, opposite_row_pairs

__all__ = ["RobustKoopmanMPC", "FALLBACK_LAYERS", "FORMULATIONS", "TUBES", "LayerProblem", "response_delays"]

#: The slack layers tried in order when the robust problem is infeasible.
FALLBACK_LAYERS = ("", "tube-prefix", "soft-tube", "elastic-tube", "nominal", "shifted-tube", "soft")

#: The layers that have no problem of their own (nothing is solved for them).
UNSOLVED_LAYERS = ("shifted-tube",)

#: What ``_solve`` puts in ``StepStats.fallback`` to ask ``_fallback`` for the declared safe input (item 8);
#: ``_fallback`` returns the kind applied (``safe-policy`` or ``safe-default``), which replaces it.
SAFE_REQUEST = "safe"

#: The default order of the slack layers per tube (item 7): the tube-prefix layer was measured with the calibrated tube.
DEFAULT_FALLBACK = {"conformal": ("tube-prefix", "nominal", "shifted-tube", "soft"), "lipschitz": ("nominal", "soft")}

#: How the tube-prefix layer starts (its method's docstring): the untightened plan when its next state keeps the
#: one-step tube, else the longest prefix (``"nominal-first"``); or always the longest feasible prefix (``"longest"``).
PREFIX_SEARCHES = ("nominal-first", "longest")

#: How the problems are formulated and solved: the numeric layer (condensed data from numpy, the default), or
#: CVXPY with the surrogate trajectory as variables (``"cvxpy"``, the printed form; ``"sparse"`` is the same)
#: or eliminated (``"condensed"``); see ``RobustKoopmanMPC._surrogate`` and ``RobustKoopmanMPC.layer_data``.
FORMULATIONS = ("numeric", "cvxpy", "sparse", "condensed")

#: When the model is not trusted (module docstring, item 8).
UNTRUSTED = ("auto", "fallback", "safe-default")

#: The declared safe input of item 8: the data-collection policy when there is one, else the input set's centre.
SAFE_DEFAULTS = ("auto", "centre")

#: Where the back-offs come from: the Lipschitz response tube (:mod:`.tube`) or calibrated residuals (:mod:`.conformal`).
TUBES = ("lipschitz", "conformal")


#: ``response_delays``: the share of its largest input response a row's response must reach.
RESPONSE_FRACTION = 0.1


def response_delays(A: np.ndarray, B: np.ndarray, rows: np.ndarray, T: int,
                    fraction: float = RESPONSE_FRACTION) -> np.ndarray:
    """Per constraint row, the first step ``k`` at which the inputs act on it: ``nominal_test_steps="auto"``.

    With ``R_{i,k} = ||r_i' A^(k-1) B||`` (``r_i = p_i' C``: the row's
    response at step ``k`` to a unit input at step 0), the delay of row ``i``
    is the least ``k <= T`` with ``R_{i,k} >= fraction max_j R_{i,j}`` (1 for a
    row the inputs do not reach). A row the inputs reach only after several
    steps (the quadrotor's horizontal speed: motor commands act on the body
    rates, the rates on the attitude, the attitude on the acceleration) must
    keep its tube over that many steps for the untightened plan to pass: by
    the step the test would fail, braking within the tube is already out of
    reach. ``fraction`` (0.1) is a declared constant, not fitted.

    Parameters
    ----------
    A, B : ndarray (N, N), (N, m)
        The lifted model.
    rows : ndarray (n_s, N)
        The constraint rows in the lifted state, ``P C``.
    T : int
        The horizon.

    Returns
    -------
    ndarray of int, shape (n_s,)
    """
    R = np.empty((T, rows.shape[0]))
    M = B
    for k in range(T):
        R[k] = np.linalg.norm(rows @ M, axis=1)
        M = A @ M
    peak = R.max(axis=0)
    reached = R >= fraction * peak[None, :]
    return np.where(peak > 0, np.argmax(reached, axis=0) + 1, 1).astype(int)


@dataclass
class LayerProblem:
    """The problem of one layer (item 7 of the module docstring), built once.

    ``U`` is the input plan, ``S`` the surrogate trajectory (a variable with
    ``formulation="sparse"``, an expression of ``U`` with ``"condensed"``),
    ``s`` the distances to the data points (Lipschitz tube) or to the
    previous point (incremental calibrated tube; ``None`` in layers without
    either), ``slacks`` the slack variables of the softened constraints and
    ``aux`` the auxiliary variables of polyhedral norm bounds (``rkmpc-qp``).
    """

    layer: str
    problem: cp.Problem
    U: cp.Variable
    S: object
    s: cp.Variable | None
    slacks: list = field(default_factory=list)
    aux: list = field(default_factory=list)


class RobustKoopmanMPC(KoopmanMPC):
    """Sound robust Koopman MPC; see the module docstring.

    Parameters (besides those of :class:`~rkmpc_bench.controllers.mpc.KoopmanMPC`)
    ----------------------------------------------------------------------------
    lipschitz : {"lower", "scaled", "validated"}, optional
        Which estimate of ``L_eps`` (module docstring, item 3; default
        ``"lower"``). This and ``lipschitz_factor``, ``online_lipschitz`` belong
        to the Lipschitz tube: given with ``tube="conformal"`` they are an error.
    lipschitz_factor : float, optional
        Multiplies the estimate (default 1; 3 for ``"scaled"``).
    online : {"none", "errors", "refit"}
        Online error data (item 4).
    offset_free : bool
        Recompute the steady state with a disturbance estimate (item 5).
    terminal : {"none", "ellipsoid"}
        Terminal set (item 6).
    slack_penalty : float
        Weight of the exact L1 penalty on softened constraints.
    tube_penalty : float, optional
        Penalty on the tube slack in the ``soft-tube`` and ``elastic-tube``
        layers (default ``slack_penalty``).
    online_lipschitz : bool, optional
        Let online data raise ``L`` (item 4; default true); ``False`` keeps the offline value.
    fallback_layers : sequence of {"tube-prefix", "soft-tube", "elastic-tube", "nominal", "shifted-tube", "soft"}, optional
        Order of the fallback layers (item 7); default ``tube-prefix, nominal,
        shifted-tube, soft`` with the calibrated tube, ``nominal, soft`` with the Lipschitz tube.
    prefix_search : {"nominal-first", "longest"}
        How the ``tube-prefix`` layer starts (:meth:`_solve_prefix`):
        ``"nominal-first"`` (default) passes the untightened plan on when it
        passes the test of ``nominal_test_steps``, else searches the longest
        feasible prefix; ``"longest"`` always searches it.
    nominal_test_steps : int or "auto"
        With ``"nominal-first"``: how many of the untightened plan's states
        must keep the tube for it to pass (1: the one-step test, the default
        until this version; more needs the calibrated tube). ``"auto"``
        (default): per constraint row, its response delay under the current
        model (:func:`response_delays`), with the calibrated tube; the
        one-step test with the other tubes (:meth:`_test_steps`).
    online_ridge : {"adaptive", "fixed"}
        With ``online="refit"``: re-apply the ridge rule to every refit
        (``"adaptive"``, the ridge only grows) or keep the offline ridge.
    solver : str, mapping or :class:`~controllers.solvers.SolverSettings`
        As for :class:`~rkmpc_bench.controllers.mpc.KoopmanMPC`; default
        ``"CLARABEL"``, the solver of the layers with a second-order cone.
    qp_solver : str, mapping, :class:`~controllers.solvers.SolverSettings` or None
        Solver (and its settings, as ``solver``) of the layers whose problem
        is a QP (no second-order cone: the ``nominal`` and ``soft`` layers),
        default ``"DAQP"`` (a dense dual active-set solver, 15-120x faster
        than Clarabel on those layers here, same optima to solver tolerance;
        ``eta_prox`` 1e-10 unless its options say otherwise; with ``reuse:
        true`` one DAQP model per layer is updated in place and warm-started
        from the last working set, :class:`~.solvers.DAQPSolver`); ``None`` or
        the same name as ``solver``: ``solver`` for every layer.
    formulation : {"numeric", "cvxpy", "sparse", "condensed"}
        ``"numeric"`` (default) emits each layer's condensed problem from numpy
        (:meth:`layer_data`; the surrogate states eliminated, ``vec(S) = free +
        pred vec(U)``, :func:`rkmpc_bench.koopman.prediction_matrix`,
        :func:`rkmpc_bench.koopman.free_response`) and solves it through the
        solver's own API (:mod:`controllers.solvers`). The CVXPY problems, built
        once with ``Parameter`` s and solved by ``problem.solve``: ``"cvxpy"``
        (= ``"sparse"``) keeps the surrogate states as variables with (10) as
        equality constraints, as printed; ``"condensed"`` eliminates them. The
        same problem every way (tests compare the plans).
    tube : {"conformal", "lipschitz"}
        Calibrated back-offs (default, item 8, :mod:`.conformal`) or the
        Lipschitz response tube (items 1, 3; needed by ``terminal="ellipsoid"``).
    alpha : float
        Target miscoverage of the calibrated tube (share of plans whose tube may fail), default 0.05.
    aci_gamma : float or "auto"
        Step size of adaptive conformal inference (0: split conformal only);
        default ``"auto"``, ``alpha / (1 - alpha)``: one miss takes the level
        to the edge of the scores (:mod:`.conformal`; 0.005 before).
    aci_tracking : float
        Relative step of the threshold beyond the largest score (the quantile
        tracker of :mod:`.conformal`; default 0.1, 0: the threshold stays at
        the largest score, the behaviour before).
    aci_narrowing : bool
        Let the online level rise above ``alpha``, narrowing the tube below the
        offline calibration (ACI as published, the behaviour before); default
        False: the online level only widens it (:mod:`.conformal`).
    conformal_shape : {"incremental", "response", "empirical"}
        Shape of the calibrated back-offs (:mod:`.conformal`): growing with the
        plan's scaled distance to the point where the disturbance estimate was
        measured (default), the model's response (the same for every plan), or
        the held-out residuals' quantiles.
    conformal_floor : float
        ``delta0`` of the incremental shape, in standard deviations of the
        training data (default 0.1).
    conformal_calibration : {"longest", "all"}
        Which held-out segments calibrate the threshold (:mod:`.conformal`,
        segment length): the longest ones when their quantile is the larger
        (default), or every one (the behaviour before). A segment cut short by
        the end of its fold has a smaller score than a whole plan would.
    online_scores : {"pool", "widen"}
        What the closed loop's segment scores do (:mod:`.conformal`, online
        scores): join the calibration pool, which may narrow the threshold
        below the offline one (default), or only widen it (``"widen"``).
    untrusted : {"auto", "fallback", "safe-default"}
        What happens when the model is not to be trusted (item 8).
    safe_default : {"auto", "centre"}
        The safe input of item 8: the data-collection policy's controller when the
        dataset has one, else the input set's centre (``"auto"``), or always the centre.
    """

    name = "rkmpc"
    formulations = FORMULATIONS

    def __init__(self, *, d_x: int = 3, d_u: int = 3, ridge="auto", history: str = "repeat", horizon: int = 10,
                 Q=1.0, R=0.01, solver="CLARABEL",
                 lipschitz: str | None = None, lipschitz_factor: float | None = None, online: str = "refit",
                 offset_free: bool = True, terminal: str = "none", slack_penalty: float = 1e4,
                 online_ridge: str = "adaptive", tube_penalty: float | None = None, online_lipschitz: bool | None = None,
                 fallback_layers=None, relative=(),
                 formulation: str | None = None, qp_solver="DAQP", tube: str = "conformal", alpha: float = 0.05,
                 aci_gamma="auto", untrusted: str = "auto", conformal_shape: str = "incremental",
                 conformal_floor: float = 0.1, safe_default: str = "auto", aci_tracking: float = 0.1,
                 aci_narrowing: bool = False, conformal_calibration: str = "longest", online_scores: str = "pool",
                 prefix_search: str = "nominal-first", nominal_test_steps: int | str = "auto"):
        super().__init__(d_x=d_x, d_u=d_u, ridge=ridge, history=history, horizon=horizon, Q=Q, R=R,
                         solver=SolverSettings.parse(solver, "solver", "CLARABEL"),   # a mapping without name: ours
                         relative=relative, formulation=formulation)
        # the Lipschitz tube's own parameters do nothing with the calibrated tube: refuse them there, not ignore them
        lipschitz_only = {k: v for k, v in (("lipschitz", lipschitz), ("lipschitz_factor", lipschitz_factor),
                                            ("online_lipschitz", online_lipschitz)) if v is not None}
        if lipschitz_only and tube != "lipschitz":
            key, value = next(iter(lipschitz_only.items()))
            raise ValueError(f"{key}: only the Lipschitz tube uses it (tube: lipschitz); with tube {tube!r} the "
                             f"back-offs are calibrated, so {key} = {value!r} would do nothing")
        lipschitz = "lower" if lipschitz is None else lipschitz
        online_lipschitz = True if online_lipschitz is None else online_lipschitz
        if lipschitz not in LIPSCHITZ:
            raise ValueError(f"lipschitz: expected one of {list(LIPSCHITZ)}, got {lipschitz!r}")
        if lipschitz_factor is None:
            lipschitz_factor = 3.0 if lipschitz == "scaled" else 1.0
        if not (isinstance(lipschitz_factor, (int, float)) and np.isfinite(lipschitz_factor) and lipschitz_factor > 0):
            raise ValueError(f"lipschitz_factor: expected a positive number, got {lipschitz_factor!r}")
        if online not in ONLINE_MODES:
            raise ValueError(f"online: expected one of {list(ONLINE_MODES)}, got {online!r}")
        if not isinstance(offset_free, bool):
            raise ValueError(f"offset_free: expected true or false, got {offset_free!r}")
        if terminal not in ("none", "ellipsoid"):
            raise ValueError(f"terminal: expected 'none' or 'ellipsoid', got {terminal!r}")
        if terminal == "ellipsoid" and tube != "lipschitz":
            raise ValueError(f"terminal: 'ellipsoid' needs tube: lipschitz (its LMI certifies the set for the "
                             f"Lipschitz tube's L), got tube {tube!r}")
        if not (isinstance(slack_penalty, (int, float)) and np.isfinite(slack_penalty) and slack_penalty > 0):
            raise ValueError(f"slack_penalty: expected a positive number, got {slack_penalty!r}")
        if online_ridge not in RIDGE_RULES:
            raise ValueError(f"online_ridge: expected one of {list(RIDGE_RULES)}, got {online_ridge!r}")
        if fallback_layers is None:   # the measured default of each tube (module docstring, item 7)
            fallback_layers = DEFAULT_FALLBACK[tube] if tube in DEFAULT_FALLBACK else ("nominal", "soft")
        layers = tuple(fallback_layers)
        if any(layer not in FALLBACK_LAYERS[1:] for layer in layers) or len(set(layers)) != len(layers):
            raise ValueError(f"fallback_layers: expected distinct names from {list(FALLBACK_LAYERS[1:])}, got {fallback_layers!r}")
        self.fallback_layers = layers
        if prefix_search not in PREFIX_SEARCHES:
            raise ValueError(f"prefix_search: expected one of {list(PREFIX_SEARCHES)}, got {prefix_search!r}")
        self.prefix_search = prefix_search
        if not (nominal_test_steps == "auto" or (isinstance(nominal_test_steps, (int, np.integer))
                                                 and not isinstance(nominal_test_steps, bool)
                                                 and 1 <= nominal_test_steps <= horizon)):
            raise ValueError(f"nominal_test_steps: expected 'auto' or an integer in [1, horizon = {horizon}], "
                             f"got {nominal_test_steps!r}")
        if nominal_test_steps not in (1, "auto") and tube != "conformal":
            raise ValueError("nominal_test_steps: only the calibrated tube tests more than one step "
                             f"(tube: conformal), got tube {tube!r}")
        self.nominal_test_steps = nominal_test_steps if nominal_test_steps == "auto" else int(nominal_test_steps)
        if qp_solver is not None:
            qp_solver = self._checked_solver(qp_solver, "qp_solver", "DAQP")
            if qp_solver.name == "DAQP":
                # DAQP regularises the singular Hessians of these layers (distances and slacks carry no quadratic
                # cost) by proximal iterations; its automatic stopping tolerance left plans 1e-5 from Clarabel's
                # on Duffing (measured), 1e-10 brings them within 1e-7 at no measurable cost
                qp_solver = qp_solver.with_default_options({"eta_prox": 1e-10})
        self.qp_solver = qp_solver
        if tube not in TUBES:
            raise ValueError(f"tube: expected one of {list(TUBES)}, got {tube!r}")
        if not (isinstance(alpha, (int, float)) and not isinstance(alpha, bool) and 0 < alpha < 1):
            raise ValueError(f"alpha: expected a miscoverage level in (0, 1), got {alpha!r}")
        self.tube, self.alpha = tube, float(alpha)
        if isinstance(aci_gamma, str) and aci_gamma != "auto":
            raise ValueError(f"aci_gamma: expected 'auto' or a nonnegative number, got {aci_gamma!r}")
        self.aci_gamma = aci_gamma if aci_gamma == "auto" else nonnegative_scalar(aci_gamma, "aci_gamma")
        self.aci_tracking = nonnegative_scalar(aci_tracking, "aci_tracking")
        if not isinstance(aci_narrowing, bool):
            raise ValueError(f"aci_narrowing: expected true or false, got {aci_narrowing!r}")
        self.aci_narrowing = aci_narrowing
        if conformal_shape not in CONFORMAL_SHAPES:
            raise ValueError(f"conformal_shape: expected one of {list(CONFORMAL_SHAPES)}, got {conformal_shape!r}")
        self.conformal_shape = conformal_shape
        if conformal_calibration not in CALIBRATION_SEGMENTS:
            raise ValueError(f"conformal_calibration: expected one of {list(CALIBRATION_SEGMENTS)}, "
                             f"got {conformal_calibration!r}")
        self.conformal_calibration = conformal_calibration
        if online_scores not in ONLINE_SCORES:
            raise ValueError(f"online_scores: expected one of {list(ONLINE_SCORES)}, got {online_scores!r}")
        self.online_scores = online_scores
        if not (isinstance(conformal_floor, (int, float)) and not isinstance(conformal_floor, bool)
                and np.isfinite(conformal_floor) and conformal_floor > 0):
            raise ValueError(f"conformal_floor: expected a positive number, got {conformal_floor!r}")
        self.conformal_floor = float(conformal_floor)
        if untrusted not in UNTRUSTED:
            raise ValueError(f"untrusted: expected one of {list(UNTRUSTED)}, got {untrusted!r}")
        self.untrusted = untrusted
        if safe_default not in SAFE_DEFAULTS:
            raise ValueError(f"safe_default: expected one of {list(SAFE_DEFAULTS)}, got {safe_default!r}")
        self.safe_default = safe_default
        self.online_ridge = online_ridge
        self.tube_penalty = float(slack_penalty if tube_penalty is None else tube_penalty)
        self.online_lipschitz = bool(online_lipschitz)
        self.lipschitz, self.lipschitz_factor, self.online = lipschitz, float(lipschitz_factor), online
        self.offset_free, self.terminal, self.slack_penalty = offset_free, terminal, float(slack_penalty)

    # --------------------------------------------------------------- offline
    def _fit_extra(self, dataset) -> None:
        m = self.model_
        # items 1, 3: the Lipschitz tube is its own part (tube.LipschitzTube): L, its online growth, W, coverage
        self.lipschitz_tube_ = None
        if self.tube == "lipschitz":
            self.lipschitz_tube_ = LipschitzTube(self.lipschitz, self.lipschitz_factor, self.online_lipschitz).fit(
                m, dataset, self.ridge_, self.d_x, self.d_u, self.history, self.relative_)
            self.L_lower_, self.L_offline_ = self.lipschitz_tube_.L_lower_, self.lipschitz_tube_.L_offline_
        else:   # the calibrated tube has no L: (9) is reported as a diagnostic only
            self.L_lower_ = self.L_offline_ = float(m.lipschitz_lower_bound())
        # the online update (item 4) is its own part: the pool of transitions and the exact refit on it
        self.online_data_ = OnlineData(self.online, self.online_ridge).fit(m, self.ridge_)
        self.terminal_feasible_ = None
        self.terminal_set_ = None
        if self.terminal == "ellipsoid":
            self._fit_terminal(dataset)
        # item 8: the declared safe default; the data-collection policy's controller (a copy: it is reset and
        # stepped here) when the data were collected around one and safe_default is "auto"
        policy = getattr(dataset, "policy", None)
        self.safe_policy_ = copy.deepcopy(policy) if self.safe_default == "auto" and policy is not None else None
        # item 8: a model that predicts its own held-out data worse than persistence is trusted nowhere
        segments = heldout_records(m, self.ridge_, self.horizon)   # the folds refitted once for all three uses
        self.prediction_skill_ = prediction_skill(m, self.ridge_, self.horizon, segments=segments)
        self.model_trusted_ = not (self.prediction_skill_ > 1.0)
        # item 8: the calibrated tube is its own part (conformal.CalibratedTube): calibration, shape, back-off values
        self.calibrated_tube_ = None
        if self.tube == "conformal":
            self.calibrated_tube_ = CalibratedTube(self.alpha, self.aci_gamma, self.conformal_shape,
                                                   self.conformal_floor, self.aci_tracking,
                                                   self.aci_narrowing, self.conformal_calibration,
                                                   self.online_scores,
                                                   ).fit(m, dataset.task.P, self.ridge_, self.horizon, segments=segments)

    def _fit_terminal(self, dataset) -> None:
        from .terminal import robust_invariant_ellipsoid

        m, task = self.model_, dataset.task
        psi_st, u_st, _ = m.steady_input(task.target)
        ell = robust_invariant_ellipsoid(m.A_, m.B_, m.E_, self.L_offline_, task.P, task.q, task.H, task.g,
                                         m.C_, task.target, u_st)
        self.terminal_set_ = ell
        self.terminal_feasible_ = bool(ell.feasible)
        self.terminal_time_s_ = float(ell.solve_time_s)

    def _build(self, task) -> None:
        """Build one problem per layer (item 7), once, sharing every ``Parameter``."""
        self.distance_ = DISTANCES[self._distance_norm()]()   # the Lipschitz tube's distance bounds (.distance)
        m = self.model_
        N, n_in = m.B_.shape
        n, T = m.C_.shape[0], self.horizon
        # the numeric problem of each layer (layers.TubeLayers): its constant blocks are made once per task and fit
        self.tube_layers_ = TubeLayers(task, m.C_, n_in, T, self.tube, self.distance_,
                                       tube_penalty=self.tube_penalty, slack_penalty=self.slack_penalty)
        refit = self.online == "refit"
        condensed = self._condensed
        self.A_par_ = cp.Parameter((N, N), name="A") if refit and not condensed else None
        self.B_par_ = cp.Parameter((N, n_in), name="B") if refit and not condensed else None
        # condensed (S eliminated): vec(S) = free + pred vec(U), both refreshed in numpy (see _surrogate)
        self.free_ = cp.Parameter(N * (T + 1), name="free_response") if condensed else None
        self.pred_ = cp.Parameter((N * (T + 1), n_in * T), name="prediction") if condensed else None
        # condensed cost ||F u||^2 + f' u + c0 with F' F = H (see _set_hessian, _set_gradient)
        self.hess_half_ = cp.Parameter((n_in * T, n_in * T), name="hessian_factor") if condensed else None
        self.grad_ = cp.Parameter(n_in * T, name="gradient") if condensed else None
        self.cost0_ = cp.Parameter(name="cost_constant") if condensed else None
        self.psi0_ = cp.Parameter(N, name="psi0")
        self.x_ref_ = cp.Parameter((n, T), name="x_ref")
        self.u_ref_ = cp.Parameter((n_in, T), name="u_ref")
        self.psi_tr_ = cp.Parameter((N, T), name="psi_tr")
        self.u_tr_ = cp.Parameter((n_in, T), name="u_tr")
        self.eps_sur_ = cp.Parameter((n, T), name="eps_sur")
        self.W_ = cp.Parameter((max(task.P.shape[0], 1) * T, T), nonneg=True, name="tube_W")
        self.psi_st_ = cp.Parameter(N, name="psi_st")
        # calibrated back-offs Gamma = c_hat sigma (tube="conformal"), one per constraint row and step
        self.backoff_ = (cp.Parameter((max(task.P.shape[0], 1), T), nonneg=True, name="conformal_backoff")
                         if self.tube == "conformal" else None)
        # incremental shape: Gamma = W s + backoff with s_j >= ||([S_j; u_j] - z_prev) / scale||_inf (conformal module)
        incremental = self.tube == "conformal" and self.conformal_shape == "incremental"
        self.z_prev_ = cp.Parameter(N + n_in, name="previous_point") if incremental else None
        if self.terminal_feasible_:
            self.Wterm_ = cp.Parameter(T, nonneg=True, name="terminal_W")
        # the tube-prefix layer's copies of W and the back-offs, zeroed after its first K steps (item 7)
        prefix = "tube-prefix" in self.fallback_layers
        self.W_pre_ = (cp.Parameter(self.W_.shape, nonneg=True, name="prefix_W", value=np.zeros(self.W_.shape))
                       if prefix else None)                                  # set per solve (_solve_prefix)
        self.backoff_pre_ = (cp.Parameter(self.backoff_.shape, nonneg=True, name="prefix_backoff",
                                          value=np.zeros(self.backoff_.shape))
                             if prefix and self.backoff_ is not None else None)
        built = ("",) + tuple(layer for layer in self.fallback_layers if layer not in UNSOLVED_LAYERS) + (
            ("nominal",) if prefix and "nominal" not in self.fallback_layers else ())
        self.layers_ = {layer: self._layer_problem(layer, task) for layer in built}
        self._solver_cache = {}
        self._pairs = opposite_row_pairs(task.P, task.q)
        robust = self.layers_[""]
        self.problem_ = robust.problem            # the robust problem (18) as corrected here
        self.U_, self.S_, self.s_ = robust.U, robust.S, robust.s

    def _problems(self) -> list:
        return [lp.problem for lp in self.layers_.values()]

    def solver_for(self, problem):
        """``qp_solver`` for the layers that are QPs (no cone), ``solver`` for the others."""
        key = id(problem)   # the layers' problems live as long as the cache (both rebuilt by _build)
        if key not in self._solver_cache:   # is_qp walks the expression tree: once per problem
            self._solver_cache[key] = self._layer_settings(problem.is_qp())
        return self._solver_cache[key]

    def _surrogate(self, U) -> tuple:
        """Surrogate trajectory (10) as an expression of ``U``, and the constraints it needs.

        ``formulation="sparse"``: a variable ``S`` with the model as equality
        constraints, as printed. ``"condensed"``: ``S`` eliminated,
        ``vec(S) = free + pred vec(U)`` with the free response
        ``free_0 = psi0``, ``free_(t+1) = A free_t + E eps_t^sur`` and
        ``pred``'s block ``(t+1, j) = A^(t-j) B`` for ``j <= t`` (zero
        otherwise) -- the same affine map, so the same problem in fewer
        variables (tested: same plans to solver tolerance).
        """
        m = self.model_
        N, T = m.B_.shape[0], self.horizon
        if self._condensed:
            return cp.reshape(self.free_ + self.pred_ @ cp.vec(U, order="F"), (N, T + 1), order="F"), []
        A = self.A_par_ if self.A_par_ is not None else m.A_
        B = self.B_par_ if self.B_par_ is not None else m.B_
        S = cp.Variable((N, T + 1), name="psi_sur")
        return S, [S[:, 0] == self.psi0_, S[:, 1:] == A @ S[:, :-1] + B @ U + m.E_ @ self.eps_sur_]

    def _distance_norm(self) -> str:
        """The norm of the Lipschitz tube's distance part (:mod:`.distance`): the exact 2-norm here."""
        return "l2"

    def _layer_problem(self, layer: str, task) -> "LayerProblem":
        """The problem of one layer (module docstring, item 7); constraints per layer, nothing switched by bounds."""
        m = self.model_
        n_in, T = m.B_.shape[1], self.horizon
        C, P, q, H, g = m.C_, task.P, task.q, task.H, task.g
        n_s = P.shape[0]
        Qh, Rh = matrix_sqrt(self.Q_), matrix_sqrt(self.R_)
        U = cp.Variable((n_in, T), name="u")
        S, cons = self._surrogate(U)
        cons.append(H @ U <= np.tile(g[:, None], (1, T)))
        if self._condensed:
            u = cp.vec(U, order="F")
            cost = cp.sum_squares(self.hess_half_ @ u) + self.grad_ @ u + self.cost0_  # = the cost below
        else:
            cost = cp.sum_squares(Qh @ (C @ S[:, 1:] - self.x_ref_)) + cp.sum_squares(Rh @ (U - self.u_ref_))
        tubed = TUBE_LAYERS
        conformal = self.tube == "conformal" and layer in tubed and n_s > 0
        tube = (self.tube == "lipschitz" and layer in tubed
                and (n_s > 0 or bool(self.terminal_feasible_)))
        incremental = conformal and self.z_prev_ is not None
        s, slacks, aux = None, [], []
        if tube:
            s = cp.Variable(T, nonneg=True, name="s")                        # distances to the data points
            c_d, aux = self.distance_.constraints(cp.vstack([S[:, :-1] - self.psi_tr_, U - self.u_tr_]), s)
            cons += c_d
        if incremental:
            s = cp.Variable(T, nonneg=True, name="s")                        # scaled distances to z_{t-1}
            scale = self.calibrated_tube_.scale_
            n_z = scale.size
            Zc = cp.vstack([S[:, :-1], U]) - cp.reshape(self.z_prev_, (n_z, 1), order="F") @ np.ones((1, T))
            D = cp.multiply(1.0 / scale[:, None], Zc)
            s_row = np.ones((n_z, 1)) @ cp.reshape(s, (1, T), order="F")
            cons += [D <= s_row, -D <= s_row]
        if n_s:
            X = P @ C @ S[:, 1:]
            qT = np.tile(q[:, None], (1, T))
            prefix = layer == "tube-prefix"    # the tube's own parameters, zeroed after the first K steps
            W, backoff = (self.W_pre_, self.backoff_pre_) if prefix else (self.W_, self.backoff_)
            Gamma = cp.reshape(W @ s, (n_s, T), order="F") if tube else None  # back-offs (tube module)
            if conformal:
                Gamma = backoff                                               # calibrated (conformal module)
                if incremental:
                    Gamma = cp.reshape(W @ s, (n_s, T), order="F") + backoff
            if layer in ("", "tube-prefix"):
                cons.append(X + Gamma <= qT)                                  # tightened (12), hard
            elif layer == "soft-tube":
                cons += [X <= qT, X[:, :1] + Gamma[:, :1] <= qT[:, :1]]       # untightened and first step hard
                if T > 1:
                    sig = cp.Variable((n_s, T - 1), nonneg=True, name="tube_slack")
                    cons.append(X[:, 1:] + Gamma[:, 1:] <= qT[:, 1:] + sig)
                    cost = cost + self.tube_penalty * cp.sum(sig)
                    slacks.append(sig)
            elif layer == "elastic-tube":
                sig = cp.Variable((n_s, T), nonneg=True, name="elastic_slack")
                cons += [X <= qT, X + Gamma <= qT + sig]                       # untightened hard, tube soft
                cost = cost + self.tube_penalty * cp.sum(sig)
                slacks.append(sig)
            elif layer == "nominal":
                cons.append(X <= qT)                                          # untightened (6e), hard
            else:                                                             # soft: exact L1 penalty
                nu = cp.Variable((n_s, T), nonneg=True, name="nominal_slack")
                cons.append(X <= qT + nu)
                cost = cost + self.slack_penalty * cp.sum(nu)
                slacks.append(nu)
        if tube and self.terminal_feasible_ and layer != "tube-prefix":
            # ||P^(1/2)(Psi_T - psi_st)|| <= ||P^(1/2)(S_T - psi_st)|| + sum_j ||P^(1/2) A^(T-1-j) E|| beta_j <= 1
            bound, c_t, aux_t = self.distance_.terminal(self.terminal_set_.sqrt_P() @ (S[:, T] - self.psi_st_))
            cons += c_t
            aux += aux_t
            if layer == "":
                cons.append(bound + self.Wterm_ @ s <= 1.0)
            else:
                sig_T = cp.Variable(nonneg=True, name="terminal_slack")
                cons.append(bound + self.Wterm_ @ s <= 1.0 + sig_T)
                cost = cost + self.tube_penalty * sig_T
                slacks.append(sig_T)
        problem = cp.Problem(cp.Minimize(cost), cons)
        assert problem.is_dcp(dpp=True)
        return LayerProblem(layer, problem, U, S, s, slacks, aux)

    # ---------------------------------------------------------------- online
    def _reset_extra(self, task) -> None:
        m = self.model_
        T = self.horizon
        self.target_ = task.target.copy()
        self.x_ref_.value = np.tile(task.target[:, None], (1, T))
        self.online_data_.reset()
        if self.lipschitz_tube_ is not None:
            self.lipschitz_tube_.reset(self.online_data_)   # L = L_offline, no plan recorded
        self.offset_ = np.zeros(m.C_.shape[0])
        self.terminal_stale_steps_ = 0
        if self.tube == "conformal":
            self.calibrated_tube_.reset(task.P, m.C_)   # ACI and the online calibration (segments, scores)
        self._refresh_model()

    # the online part's current model and pool (:class:`rkmpc_bench.online.OnlineData`), read-only here
    A_data_ = property(lambda self: self.online_data_.A_data_, doc="The current learned rows ``A_data`` (item 4).")
    B_data_ = property(lambda self: self.online_data_.B_data_, doc="The current learned rows ``B_data`` (item 4).")
    pool_Z_ = property(lambda self: self.online_data_.Z_, doc="The pool's regressors ``[Psi; u]``.")
    pool_X_ = property(lambda self: self.online_data_.X_, doc="The pool's next states.")
    pool_E_ = property(lambda self: self.online_data_.E_, doc="The pool's errors (5) under the current model.")
    ridge_online_ = property(lambda self: self.online_data_.ridge_, doc="The ridge of the current model.")
    online_points_ = property(lambda self: self.online_data_.points_, doc="Transitions added in this episode.")

    def _assembled(self) -> tuple[np.ndarray, np.ndarray]:
        """The current lifted ``(A, B)`` from ``(A_data, B_data)``, assembled once per model change."""
        src = getattr(self, "_assembled_src", None)   # the arrays themselves (an id could be reused)
        if src is None or src[0] is not self.A_data_ or src[1] is not self.B_data_:
            A, B, _ = self.lifting_.assemble(self.A_data_, self.B_data_)
            self._assembled_AB, self._assembled_src = (A, B), (self.A_data_, self.B_data_)
        return self._assembled_AB

    def _A_full(self) -> np.ndarray:
        return self._assembled()[0]

    def _B_full(self) -> np.ndarray:
        return self._assembled()[1]

    def _refresh_model(self) -> None:
        """Push the current model, tube coefficients and steady state into the parameters."""
        A, B = self._assembled()
        if self.A_par_ is not None:
            assign(self.A_par_, A)
            assign(self.B_par_, B)
        if self.pred_ is not None:
            pred = prediction_matrix(A, B, self.horizon)
            assign(self.pred_, pred)
            self._set_hessian(pred)
        task = self.task_
        rows = task.P @ self.model_.C_ if task.P.shape[0] else np.zeros((1, A.shape[0]))
        if self.tube == "conformal":
            if self.nominal_test_steps == "auto":   # the tube-prefix layer's test follows the model (_test_steps)
                self.test_steps_ = response_delays(A, B, rows, self.horizon)
            # the response and incremental shapes follow the refitted model; the empirical one is fixed at fit
            self.calibrated_tube_.refresh(A, self.model_.E_, rows)
            self._set_conformal_backoff()   # no layer holds the Lipschitz tube: its coefficients are not needed
        else:
            self._refresh_lipschitz_tube(A, rows)
        self._update_steady_state()

    def _refresh_lipschitz_tube(self, A, rows) -> None:
        """The Lipschitz tube's coefficients ``W`` (and the terminal gains) for the current model and ``L``."""
        tm = self.lipschitz_tube_.refresh(A, self.model_.E_, rows, self.horizon)
        self._W_value = tm.W_stacked()  # computed once per model/L change
        if self._pairs[0].size:   # (T, pairs): W[i, t, 0] + W[i', t, 0] for the certificate in _tube_infeasible
            self._pair_W0 = tm.W[self._pairs[0], :, 0].T + tm.W[self._pairs[1], :, 0].T
        assign(self.W_, self._W_value)
        if self.terminal_feasible_:
            Ph = self.terminal_set_.sqrt_P()
            T = self.horizon
            Ak = [self.model_.E_]
            for _ in range(1, T):
                Ak.append(A @ Ak[-1])
            gains = np.array([np.linalg.norm(Ph @ Ak[T - 1 - j], 2) for j in range(T)])
            self._Wterm_value = np.clip(gains @ tm.M, 0.0, None)
            assign(self.Wterm_, self._Wterm_value)

    def _incremental_now(self) -> bool:
        """Whether this step's back-offs use the incremental shape (there is a previous point ``z_{t-1}``)."""
        return self.z_prev_ is not None and self.psi_ is not None

    def _set_conformal_backoff(self) -> None:
        """Push the calibrated tube's back-off values (:meth:`~.conformal.CalibratedTube.backoff`) into the problems."""
        incremental = self._incremental_now()
        self._gamma_value, W = self.calibrated_tube_.backoff(incremental)
        assign(self.backoff_, self._gamma_value)
        if W is not None:
            self._W_value = W
            assign(self.W_, self._W_value)
            self._backoff_incremental = incremental
        # the pair certificate's sums (_tube_infeasible), once per change of the values, not per step
        i, k, _ = self._pairs
        if i.size:
            g = self._gamma_value
            self._pair_gamma = (g[i] + g[k]).T                                    # (T, pairs)
            if W is not None:
                W0 = W[:, 0].reshape((g.shape[0], self.horizon), order="F")
                self._pair_Wc0 = (W0[i] + W0[k]).T

    # the calibrated tube's figures that the layers read (:class:`~.conformal.CalibratedTube`)
    c_hat_ = property(lambda self: self.calibrated_tube_.c_hat_, doc="The calibrated tube's current threshold.")
    aci_ = property(lambda self: self.calibrated_tube_.aci_, doc="Adaptive conformal inference of this episode.")
    calibration_ = property(lambda self: self.calibrated_tube_.calibration_, doc="The online calibration.")

    def _update_steady_state(self) -> None:
        offset = self.offset_ if self.offset_free else None
        psi_st, u_st, _ = steady_state(self.lifting_, self.A_data_, self.B_data_, self.target_, offset)
        if not self.offset_free:
            u_st = np.zeros_like(u_st)  # the paper's cost penalises u itself
        assign(self.psi_st_, psi_st)
        self.u_st_ = u_st
        assign(self.u_ref_, np.tile(u_st[:, None], (1, self.horizon)))

    def _observe(self, psi) -> None:
        """Learn from the transition that ended at ``psi`` (online items 3-5; conformal scores and ACI)."""
        n = self.model_.C_.shape[0]
        z = np.concatenate([self.psi_, self.u_prev_])
        x = psi[:n]
        online = self.online_data_
        err = online.error(self.psi_, self.u_prev_, x)
        if self.tube == "conformal":
            # residuals of the open segments at the new state (OnlineCalibration.score): ACI's level, coverage
            self.calibration_.score(x, self.u_prev_)
            if self.aci_.threshold != self.c_hat_:
                self._set_conformal_backoff()
        self.offset_ = err
        changed = online.add(z, x, err)     # "refit": every pool error recomputed under the refitted model
        if changed:
            self.offset_ = online.E_[-1].copy()             # the error under the refitted model
        if self.lipschitz_tube_ is not None:
            # the recorded plan's one-step coverage, and L raised by the enlarged pool (items 3, 4)
            changed = self.lipschitz_tube_.observe(z, err, online, changed) or changed
        if changed:
            self._refresh_model()
        elif self.offset_free:
            self._update_steady_state()
        if self.numeric and self.tube == "conformal":
            # the robust layer's matrix for the refreshed model and threshold, here rather than in the next act,
            # and its solver's factorisation of it (DAQP: Solver.prepare; the act then passes the right sides)
            nums = self._layer_numbers()
            self.tube_layers_.prepare("", nums)
            solver = self._numeric_solvers.get("")
            if solver is not None:
                solver.prepare(self.tube_layers_.data("", nums)[0])

    def _reference_trajectory(self, psi) -> tuple[np.ndarray, np.ndarray]:
        """``(Psi (N, T), U (m, T))``: the lifted states and inputs near which the Lipschitz tube's data points are chosen.

        The previous plan shifted by one step (its first state replaced by the
        measured ``psi``) when the last step's plan acted, else the nominal
        rollout under ``u_st``. No solve (unlike the paper's selection (19),
        :meth:`PaperRobustKoopmanMPC._selection_reference`).
        """
        T = self.horizon
        if self.plan_ is not None and getattr(self, "_last_S", None) is not None and self.plan_age_ == 0:
            S, U = self._last_S, self.plan_
            ref_psi = np.hstack([S[:, 1:T], S[:, T:T + 1]])
            ref_u = np.hstack([U[:, 1:], U[:, -1:]])
            ref_psi[:, 0] = psi
            return ref_psi, ref_u
        U = np.tile(self.u_st_[:, None], (1, T))
        A, B = self._A_full(), self._B_full()
        out = np.empty((psi.shape[0], T))
        cur = psi
        for t in range(T):
            out[:, t] = cur
            cur = A @ cur + B @ U[:, t]
        return out, U

    def _solve(self, psi):
        conformal = self.tube == "conformal"
        if self.untrusted == "auto" and not self.model_trusted_:
            # item 8: the model fails the held-out skill test: no layer of it acts, the task's safe input does
            if conformal:
                self._start_segment(psi)
            self._forget_plan()
            self._last_S = None
            return None, StepStats(0.0, "untrusted_model", fallback=SAFE_REQUEST,
                                   extra={"certified": False, "robust": False})
        if conformal:
            # the offset-free predictor of the calibration (conformal module): eps^sur = d_t at every step
            assign(self.eps_sur_, np.tile(self.offset_[:, None], (1, self.horizon)))
            if self.z_prev_ is not None:
                if self._backoff_incremental != self._incremental_now():
                    self._set_conformal_backoff()
                # z_{t-1}; at the first step (W = 0 then) the current point, which only keeps s bounded
                z_prev = (np.concatenate([self.psi_, self.u_prev_]) if self.psi_ is not None
                          else np.concatenate([psi, self.u_st_]))
                assign(self.z_prev_, z_prev)
        else:
            ref_psi, ref_u = self._reference_trajectory(psi)
            Zp = self.pool_Z_
            N = psi.shape[0]
            d2 = (self.online_data_.Z_sqnorm_[:, None] - 2 * Zp @ np.vstack([ref_psi, ref_u])
                  + np.sum(ref_psi ** 2, axis=0) + np.sum(ref_u ** 2, axis=0))
            idx = np.argmin(d2, axis=0)
            assign(self.psi_tr_, Zp[idx, :N].T)
            assign(self.u_tr_, Zp[idx, N:].T)
            assign(self.eps_sur_, self.pool_E_[idx].T)
        assign(self.psi0_, psi)
        if self.free_ is not None:
            free = free_response(self._A_full(), self.model_.E_, psi, self.eps_sur_.value).ravel(order="F")
            assign(self.free_, free)
            self._set_gradient(free)
        t_total, status0, prefix_k = 0.0, None, 0
        certified = self._tube_infeasible(psi)
        nominal_failed = False              # the tube-prefix layer solved the nominal problem this step, unsolved
        for layer in ("",) + self.fallback_layers:
            if layer == "shifted-tube":
                if self._shifted_keeps_tube(psi):
                    # the base class's shifted fallback applies the plan; only its name is this layer's
                    return self._no_plan(psi, t_total, status0 or "infeasible", fallback="shifted-tube")
                continue
            lp = self.layers_[layer]
            if layer in certified:          # no solve: infeasible by the certificate of _tube_infeasible
                status0 = status0 or "infeasible"
                continue
            if layer == "nominal" and nominal_failed:
                continue                    # the same problem, already unsolved in this step: not solved again
            self._before_solve(lp, psi)
            if layer == "tube-prefix":
                status, t_solve, prefix_k, lp, status_n = self._solve_prefix(lp, psi)
                nominal_failed = status_n is not None and not self.solved(status_n)
                layer = lp.layer                  # "nominal" when the untightened plan keeps the one-step tube
            else:
                status, t_solve = self._solve_layer(lp, psi)
            t_total += t_solve if np.isfinite(t_solve) else 0.0
            status0 = status0 or status
            if self.solved(status):
                break
        else:
            return self._no_plan(psi, t_total, status0)
        self._answered = lp
        U, value, slack = self._layer_solution(lp)
        S = self._surrogate_value(U, lp)
        self._last_S = S
        n_s = self.task_.P.shape[0]
        backoffs = np.zeros((self.horizon + 1, n_s))
        if conformal:
            self._start_segment(psi)
            if n_s and layer in TUBE_LAYERS:
                backoffs[1:] = self._plan_gamma(U, S).T
        else:
            z0 = np.concatenate([psi, U[:, 0]])
            z0_tr = np.concatenate([self.psi_tr_.value[:, 0], self.u_tr_.value[:, 0]])
            self.lipschitz_tube_.record_plan(z0, self.eps_sur_.value[:, 0].copy(), z0_tr)
        if n_s and lp.s is not None and not conformal:
            # the plan's own tube: W s* with the least admissible s* (s has no cost, so the solver's s
            # may be any larger value; W >= 0 makes W s* <= W s, so the plan meets X + W s* <= q too)
            s_plan = self.distance_.least(np.vstack([S[:, :-1] - self.psi_tr_.value, U - self.u_tr_.value]))
            backoffs[1:] = (self._W_value @ s_plan).reshape((n_s, self.horizon), order="F").T
        if layer == "tube-prefix":
            backoffs = backoffs[:prefix_k + 1]   # the plan claims its tube at k <= K only
        planned = (self.model_.C_ @ S).T
        # status: that of the robust problem itself (not of the layer that answered)
        # certified: the robust layer acted with a calibrated tube (a Lipschitz-tube step is robust, not calibrated)
        # (incremental shape: not at an episode's first step, which has no realised residual to calibrate from)
        certified = (layer == "" and conformal and bool(np.isfinite(self.c_hat_))
                     and (self.z_prev_ is None or self._incremental_now()))
        stats = StepStats(t_total, status0, value,
                          fallback=layer, planned_states=planned, backoffs=backoffs,
                          extra={"slack": slack, "L_eps": self.L_, "layer_status": status,
                                 "certified": certified, "robust": layer == "",
                                 "tube_steps": self.horizon if layer == "" else prefix_k})
        if self.terminal_feasible_:
            # the ellipsoid was certified (LMI) for the offline model; a refit since makes that certificate stale:
            # the terminal constraint is still imposed, but recursive feasibility no longer follows from it
            fresh = self.A_data_ is self.model_.A_data_ or np.array_equal(self.A_data_, self.model_.A_data_)
            stats.extra["terminal_certificate"] = bool(fresh and self.L_ <= self.L_offline_)
            self.terminal_stale_steps_ += int(not stats.extra["terminal_certificate"])
        if layer != "" and self.untrusted == "safe-default" and not self._one_step_safe(psi, U, S):
            # item 8: no certified layer, and the one-step tube cannot keep the next state safe under the
            # untightened layer's input: that layer trusts a model the tube does not back; apply the safe input
            self._last_S = None
            self._forget_plan()   # the applied input is not the plan's: no one-step coverage sample
            stats.planned_states = stats.backoffs = None
            stats.fallback = SAFE_REQUEST
            return None, stats
        return U, stats

    def _no_plan(self, psi, t_total: float, status: str, fallback: str = "") -> tuple[None, StepStats]:
        """No layer's plan acts at this step (a fallback does, ``fallback`` if named): its bookkeeping and stats."""
        self._last_S = None
        self._forget_plan()
        self._answered = None
        if self.tube == "conformal":
            self._start_segment(psi)
        return None, StepStats(t_total, status, fallback=fallback, extra={"certified": False, "robust": False})

    def _forget_plan(self) -> None:
        """No plan of the Lipschitz tube acts at this step: no one-step coverage sample at the next transition."""
        if self.lipschitz_tube_ is not None:
            self.lipschitz_tube_.forget_plan()

    tube_ = property(lambda self: self.lipschitz_tube_.matrices_,
                     doc="The Lipschitz tube's coefficients of the current model and ``L`` (its part's last refresh).")

    @property
    def L_(self) -> float:
        """The current ``L_eps`` (the Lipschitz tube's; the offline diagnostic (9) with the calibrated tube)."""
        return self.lipschitz_tube_.L_ if self.lipschitz_tube_ is not None else self.L_offline_

    def _solve_prefix(self, lp: "LayerProblem", psi) -> tuple[str, float, int, "LayerProblem", str]:
        """The ``tube-prefix`` layer: the untightened plan if it keeps the tube where tested, else the longest tube prefix.

        First the ``nominal`` problem (untightened constraints, no tube) is
        solved; if its plan keeps its tube over the tested steps
        (:meth:`_test_steps`: each row's response delay by default,
        :meth:`_tube_kept`; with one step, :meth:`_one_step_safe`: the
        calibrated statement about the next state holds for it), that plan
        answers, as the ``nominal`` layer. Otherwise
        the answer is the plan that keeps the tube for the largest ``K < T``
        steps: the robust problem with the back-offs of steps
        ``k > K`` set to zero (the untightened constraint (6e) there):
        ``p_i' C S_k + Gamma_{i,k} <= q_i`` for ``k <= K``, ``p_i' C S_k <= q_i``
        after. Its feasible set shrinks as ``K`` grows (``Gamma >= 0`` adds
        constraints), so feasibility is monotone in ``K`` and any search that
        brackets the boundary finds the same largest feasible ``K`` in ``[1, T - 1]``.
        The search starts one above the ``K`` of the last prefix step of the
        episode, gallops up (while feasible) or down (while not) by doubling
        steps, and bisects what is left: two solves when ``K`` stays or grows
        by one, as on consecutive prefix steps (measured: 2 on most such steps
        of ``duffing_paper`` instead of the 4 of a bisection); the first
        prefix step of an episode bisects, in ``ceil(log2 T)`` solves. The
        answer of that ``K`` is the one of its own solve, kept on the numeric
        path with a solver whose result does not depend on the solves before
        it (:meth:`_prefix_answers_kept`), else solved again when the last
        solve was of another ``K``. ``K = T`` is
        the robust layer (it failed), ``K = 0`` the ``nominal`` layer; the
        pair certificate of :meth:`_tube_infeasible` caps ``K``. Such a plan
        is not certified: the calibration is of whole-horizon tubes, and the
        state may leave the tube after step ``K`` (its back-offs are reported
        for ``k <= K`` only, which is what the runner's tube check checks).
        Returns ``(status, solver time, K, the layer that answered, the
        nominal problem's status)``; ``K = 0`` when the nominal plan answered
        or no ``K >= 1`` is feasible. With ``prefix_search="longest"`` the
        nominal plan is not tried first (nor solved: its status is ``None``)
        and the longest feasible prefix always answers.

        Why the nominal plan first: measured on seeds 0-19 (module docstring,
        item 7), the longest prefix alone made Van der Pol safe but steered
        Duffing's ``weak_actuator`` by a model that is wrong where its state
        goes (10/20 -> 18/20 violating runs); a plan whose next state already
        keeps the tube is left alone, and the prefix acts where the untightened
        plan would put the next state at risk.
        """
        T = self.horizon
        status_n, t_n = None, 0.0                     # "longest": the nominal problem is not solved here
        if self.prefix_search == "nominal-first":
            nominal = self.layers_["nominal"]
            self._before_solve(nominal, psi)
            status_n, t_n = self._solve_layer(nominal, psi)
            t_n = t_n if np.isfinite(t_n) else 0.0
        if status_n is not None and self.solved(status_n):
            U = self._layer_solution(nominal)[0]
            S = self._surrogate_value(U, nominal)
            k = self._test_steps()
            if self._one_step_safe(psi, U, S) if isinstance(k, int) and k == 1 else self._tube_kept(U, S, k):
                return status_n, t_n, 0, nominal, status_n
        n_s = max(self.task_.P.shape[0], 1)
        W = getattr(self, "_W_value", None)
        gamma = getattr(self, "_gamma_value", None)

        def set_prefix(K):
            if W is not None:
                Wk = W.reshape(T, n_s, T).copy()      # rows i + n_s k of W: (k, i) blocks
                Wk[K:] = 0.0
                assign(self.W_pre_, Wk.reshape(W.shape))
            else:
                assign(self.W_pre_, np.zeros(self.W_pre_.shape))
            if self.backoff_pre_ is not None:
                g = gamma.copy()
                g[:, K:] = 0.0
                assign(self.backoff_pre_, g)

        lo, hi = 0, min(T, self._prefix_cap + 1)      # lo: feasible (or 0), hi: infeasible
        t_total, status_lo, status_last, last = t_n, "infeasible", "infeasible", None
        answers = {}                                  # K -> the numeric answer of its feasible solve

        def probe(K) -> bool:
            nonlocal t_total, last, status_last, status_lo
            set_prefix(K)
            status, t = self._solve_layer(lp, psi)
            t_total += t if np.isfinite(t) else 0.0
            last, status_last = K, status
            if not self.solved(status):
                return False
            status_lo = status
            if self.numeric:
                answers[K] = self._numeric_answer
            return True

        guess = getattr(self, "_prefix_guess", 0)
        lo = largest_feasible(probe, lo, hi, start=guess + 1 if guess else None)
        if lo == 0:
            return status_last, t_total, 0, lp, status_n
        self._prefix_guess = lo
        if last != lo:
            if self._prefix_answers_kept(lp):         # the same data give the same answer: no second solve
                self._numeric_answer = answers[lo]
                set_prefix(lo)
            else:
                set_prefix(lo)
                status_lo, t = self._solve_layer(lp, psi)
                t_total += t if np.isfinite(t) else 0.0
        return status_lo, t_total, lo, lp, status_n

    def _prefix_answers_kept(self, lp: "LayerProblem") -> bool:
        """Whether the prefix search may keep a probe's answer instead of solving its ``K`` again.

        Only on the numeric path, and only with a solver whose result does
        not depend on the solves before it (:attr:`~controllers.solvers.Solver.keeps_state`):
        then the kept answer is the one a second solve would give, bit for bit.
        """
        if not self.numeric:
            return False
        solver = self._numeric_solvers.get(lp.layer)
        return solver is not None and not solver.keeps_state

    def _shifted_keeps_tube(self, psi) -> bool:
        """The ``shifted-tube`` layer's test: the previous plan, shifted by one step, keeps its next state safe.

        The plan is the last one a layer solved (with the base class's
        ``plan_age_`` shifts since); its next input is the one after those
        already applied. Its next lifted state under the current model is
        (10) at ``t = 0``, ``A Psi_0 + B u + E eps_0^sur``, and the test is
        :meth:`_one_step_safe` with the tube in use. ``False`` when no plan
        is left (none solved yet in this episode, or all ``T`` inputs used).

        Why this layer comes before ``soft`` (module docstring, item 7): when
        neither the tube nor the untightened constraints can be met under the
        current model, the infeasibility is that model's long-range
        prediction, made where it has no data; the shifted plan is the one a
        layer accepted at the previous step (the candidate of the classical
        recursive-feasibility argument, exact for an exact model), and it is
        kept only while the one-step tube, the part of the prediction that
        the calibration backs, keeps its next state in the safe set. Nothing
        is certified by it.
        """
        if self.plan_ is None or self.plan_age_ + 1 >= self.plan_.shape[1]:
            return False
        U = self.plan_[:, self.plan_age_ + 1:]
        psi1 = self._A_full() @ psi + self._B_full() @ U[:, 0] + self.model_.E_ @ self.eps_sur_.value[:, 0]
        return self._one_step_safe(psi, U, np.column_stack([psi, psi1]))

    def _one_step_safe(self, psi, U, S) -> bool:
        """Whether the one-step tube keeps the next state of plan ``(U, S)`` inside the safe set (item 8).

        ``p_i' C S_1 + Gamma_{i,1} <= q_i`` for every row, with the one-step
        back-off of the tube in use: ``c_hat sigma_{i,1}`` (conformal) or
        ``||p_i' C E|| L ||[Psi_0; u_0] - z_0^tr||`` (Lipschitz, the ``j = 0``
        term of the tube bound, with the data point the surrogate used).
        """
        task = self.task_
        if not task.P.shape[0]:
            return True
        x1 = task.P @ (self.model_.C_ @ S[:, 1])
        if self.tube == "conformal":
            g1 = self._gamma_value[:, 0]
            if self.z_prev_ is not None:
                s0 = scaled_distance(np.concatenate([psi, U[:, 0]]), self.z_prev_.value,
                                     self.calibrated_tube_.scale_)[0]
                g1 = g1 + self._W_value[:task.P.shape[0], 0] * s0
        else:
            z0 = np.concatenate([psi, U[:, 0]])
            z0_tr = np.concatenate([self.psi_tr_.value[:, 0], self.u_tr_.value[:, 0]])
            g1 = np.linalg.norm(task.P @ self.model_.C_ @ self.model_.E_, axis=1) * self.L_ * np.linalg.norm(z0 - z0_tr)
        return bool(np.all(x1 + g1 <= task.q + 1e-9))

    def _test_steps(self):
        """How many of the untightened plan's states the tube-prefix layer tests: an int, or one per constraint row.

        ``nominal_test_steps="auto"`` is each row's response delay under the
        current model (:func:`response_delays`, refreshed with the model) with
        the calibrated tube, and the one-step test with the others, which
        have no plan-specific multi-step back-offs to test against.
        """
        if self.nominal_test_steps != "auto":
            return self.nominal_test_steps
        return self.test_steps_ if self.tube == "conformal" else 1

    def _tube_kept(self, U, S, k) -> bool:
        """Whether plan ``(U, S)`` keeps its own calibrated tube at its first ``k`` steps (``k = 1``: :meth:`_one_step_safe`).

        ``p_i' C S_j + Gamma_{i,j} <= q_i`` for ``j <= k`` (``k`` an int, or
        one per row: ``j <= k_i``) with the plan's back-offs as reported
        (``gamma + W s`` with the plan's own distances under the incremental
        shape); the tube-prefix layer's test with ``nominal_test_steps = k``.
        """
        task = self.task_
        n_s, T = task.P.shape[0], self.horizon
        if not n_s:
            return True
        X = task.P @ self.model_.C_ @ S[:, 1:]
        tested = np.arange(1, T + 1)[None, :] <= np.broadcast_to(np.asarray(k), (n_s,))[:, None]
        return bool(np.all((X + self._plan_gamma(U, S) <= task.q[:, None] + 1e-9) | ~tested))

    def _plan_gamma(self, U, S) -> np.ndarray:
        """The calibrated back-offs ``(n_s, T)`` of plan ``(U, S)``: ``gamma``, plus ``W s`` with the plan's own distances.

        Under the incremental shape ``W >= 0``, so the least admissible ``s``,
        the plan's own scaled distances to ``z_{t-1}``, gives the plan's tube
        (``W`` is zero at a step without a previous point).
        """
        gamma = self._gamma_value
        if self.z_prev_ is None:
            return gamma
        s = scaled_distance(np.vstack([S[:, :-1], U]).T, self.z_prev_.value, self.calibrated_tube_.scale_)
        return gamma + (self._W_value @ s).reshape(gamma.shape, order="F")

    def reset(self, obs, task) -> None:
        super().reset(obs, task)
        self._prefix_guess = 0   # the last K of the tube-prefix search in this episode (0: none yet)
        if self.safe_policy_ is not None:
            self.safe_policy_.reset(np.asarray(obs, dtype=float), task)

    def _fallback(self, psi, stats):
        """The fallback that ``_solve`` named in ``stats.fallback``, else the base class's.

        After item 8's refusal (:data:`SAFE_REQUEST`) the declared safe input:
        the data-collection policy's action (``safe-policy``) when there is
        one (``safe_default="auto"``), else the input set's centre
        (``safe-default``). After the ``shifted-tube`` layer's test passed, the
        base class's shifted plan under that layer's name.
        """
        if stats.fallback == SAFE_REQUEST:
            self.plan_ = None
            if self.safe_policy_ is not None:
                x = psi[: self.model_.C_.shape[0]]   # the measured state: the current block of the lifted state
                return np.asarray(self.safe_policy_.act(x), dtype=float), "safe-policy"
            return self.u_default_, "safe-default"
        if stats.fallback == "shifted-tube":   # the shifted-tube layer answered (its test passed in _solve)
            u, _ = super()._fallback(psi, stats)
            return u, "shifted-tube"
        return super()._fallback(psi, stats)

    def _start_segment(self, psi) -> None:
        """Open the conformal segment of this step (scored as the next ``T`` states arrive).

        With the incremental shape the segment keeps the previous point
        ``z_{t-1}`` and the model's gains, and its shape is built as its
        inputs arrive (:meth:`~.conformal.OnlineCalibration.score`); an
        episode's first step has no previous point and opens no segment (it
        is not scored, as in the calibration).
        """
        if self.z_prev_ is not None and self.psi_ is None:
            self.calibration_.open(None)
            return
        A, B = self._assembled()
        incremental = self.z_prev_ is not None
        tube = self.calibrated_tube_
        self.calibration_.open(psi.copy(), A=A, B=B, Ed=self.model_.E_ @ self.offset_, sigma=tube.sigma_,
                               c=tube.c_hat_,
                               z_prev=np.concatenate([self.psi_, self.u_prev_]) if incremental else None,
                               gains=tube.gains_ if incremental else None)

    def _set_hessian(self, pred) -> None:
        """Condensed cost, part 1 (per model change): ``H = Bx' Qbar Bx + Rbar``.

        With ``vec(S) = free + pred vec(U)``, the tracking cost (4a) on the
        surrogate, ``sum_t ||Q^(1/2)(C S_t - x_ref,t)||^2 + ||R^(1/2)(u_t - u_ref,t)||^2``
        (``t = 1..T`` resp. ``0..T-1``), is ``u' H u + f' u + c0`` with
        ``u = vec(U)``, ``Bx = (I_T kron C) pred[N:]`` (the predicted outputs'
        input map), ``r = (I_T kron C) free[N:] - vec(x_ref)``, ``Qbar = I_T
        kron Q``, ``Rbar = I_T kron R``, ``f = 2 (Bx' Qbar r - Rbar vec(u_ref))``
        and ``c0 = r' Qbar r + vec(u_ref)' Rbar vec(u_ref)``. One quadratic
        form in the ``m T`` inputs replaces ``n T`` auxiliary variables and
        their dense equality rows in the solver's problem. (CVXPY's DPP does not
        take ``quad_form`` with a parameter matrix, so the problem holds
        ``||F u||^2`` with ``F = H^(1/2)``: ``m T`` auxiliaries instead of ``n T``.)
        """
        C, N, T = self.model_.C_, self.psi0_.shape[0], self.horizon
        n = C.shape[0]
        # block t of Bx: C pred[block t+1] (pred's blocks are row blocks of N, so a reshape (T, N, mT))
        Bx_t = np.einsum("ij,tjk->tik", C, pred[N:].reshape(T, N, -1))     # (T, n, mT)
        Bx = Bx_t.reshape(n * T, -1)
        if getattr(self, "_Qbar", None) is None or self._Qbar.shape[0] != n * T:
            self._Qbar = np.kron(np.eye(T), self.Q_)
            self._Rbar = np.kron(np.eye(T), self.R_)
        self._Bx = Bx
        QBx = np.matmul(self.Q_, Bx_t).reshape(n * T, -1)               # Qbar Bx, block by block
        H = Bx.T @ QBx + self._Rbar                                         # Bx' Qbar Bx + Rbar
        H = 0.5 * (H + H.T)
        try:
            F = np.linalg.cholesky(H).T          # F' F = H; R > 0 makes H positive definite
        except np.linalg.LinAlgError:
            F = matrix_sqrt(H)                   # R = 0 allowed: H only semidefinite
        self._Hc = H
        assign(self.hess_half_, F)

    def _set_gradient(self, free) -> None:
        """Condensed cost, part 2 (per step): ``f`` and ``c0`` of :meth:`_set_hessian`."""
        C, N, T = self.model_.C_, self.psi0_.shape[0], self.horizon
        r = (C @ free[N:].reshape(T, N).T).ravel(order="F") - self.x_ref_.value.ravel(order="F")
        uref = self.u_ref_.value.ravel(order="F")
        Qr = self._Qbar @ r
        Ru = self._Rbar @ uref
        assign(self.grad_, 2.0 * (self._Bx.T @ Qr - Ru))
        assign(self.cost0_, float(r @ Qr + uref @ Ru))

    def _tube_infeasible(self, psi) -> set:
        """The tube layers whose problem is infeasible by a cheap certificate (no solve needed).

        For a pair of opposite constraint rows ``p_i = -p_k`` (the two sides
        of a box, :func:`opposite_row_pairs`), adding the two tightened
        constraints of step ``t`` cancels the plan:
        ``Gamma_{i,t} + Gamma_{k,t} <= q_i + q_k``. With ``Gamma = W s``,
        ``W >= 0``, ``s_j >= 0`` and ``s_0 >= ||[Psi_0 - Psi_0^tr; u_0 - u_0^tr]||
        >= ||Psi_0 - Psi_0^tr||`` (``S_0 = Psi_0`` is given; the distance
        bound of ``rkmpc-qp`` is larger still, the distance part's ``least`` with a
        zero input part), every feasible point has
        ``(W[i,t,0] + W[k,t,0]) ||Psi_0 - Psi_0^tr|| <= q_i + q_k``. If that
        fails for some pair and ``t``, no plan exists: the robust layer
        (all ``t``) resp. the ``soft-tube`` layer (hard at ``t = 1``) is
        infeasible, and is skipped with status ``infeasible``. The test is
        sufficient, not necessary: a layer it passes is solved as before.
        """
        self._prefix_cap = self.horizon
        if not self._pairs[0].size:
            return set()
        if self.tube == "conformal":
            # constant back-offs: Gamma_i + Gamma_k > q_i + q_k at some step proves the robust layer infeasible
            base, slope, s0 = self._pair_gamma, None, 0.0
            if self.z_prev_ is not None and self._incremental_now():
                # + (W[i,t,0] + W[k,t,0]) s_0 with s_0 >= ||(Psi_t - Psi_{t-1}) / scale||_inf (S_0 = Psi_t is given)
                N = psi.shape[0]
                s0 = float(np.max(np.abs((psi - self.z_prev_.value[:N]) / self.calibrated_tube_.scale_[:N])))
                slope = self._pair_Wc0
        else:
            d0 = psi - self.psi_tr_.value[:, 0]
            s0 = float(self.distance_.least(np.vstack([d0[:, None], np.zeros((self.u_tr_.shape[0], 1))]))[0])
            base, slope = None, self._pair_W0
        excess = pair_certificate(self._pairs[2], base, slope, s0)
        bad = np.flatnonzero(np.any(excess, axis=1))
        self._prefix_cap = int(bad[0]) if bad.size else self.horizon   # a prefix K > this is infeasible too
        out = set()
        if np.any(excess):
            out.add("")
            if np.any(excess[0]):
                out.add("soft-tube")
        return out

    # ------------------------------------------------------------ numeric layer
    @property
    def _condensed(self) -> bool:
        """Whether the surrogate states are eliminated (``vec(S) = free + pred vec(U)``): numeric and condensed."""
        return self.formulation in ("numeric", "condensed")

    def _layer_settings(self, qp: bool) -> SolverSettings:
        """``qp_solver`` for a layer whose problem is a QP, ``solver`` otherwise (``qp_solver`` None or the same name)."""
        if qp and self.qp_solver is not None and self.qp_solver.name != self.solver.name:
            return self.qp_solver
        return self.solver

    def reference_problem(self, key: str):
        """The CVXPY problem of layer ``key`` (condensed with ``formulation: numeric``)."""
        return self.layers_[key].problem

    def _solve_layer(self, lp: "LayerProblem", psi) -> tuple[str, float]:
        """Solve one layer: its numeric data (:meth:`layer_data`) or, with a CVXPY formulation, its problem."""
        if not self.numeric:
            return self._solve_problem(lp.problem)
        data, layout = self.layer_data(lp.layer)
        res = self._solve_numeric(lp.layer, data, self._layer_settings(isinstance(data, QPData)))
        self._numeric_answer = (lp.layer, res, layout)
        return res.status, res.solver_time_s

    def _layer_solution(self, lp: "LayerProblem") -> tuple[np.ndarray, float, float]:
        """``(U, objective, slack)`` of the layer solved last: the input plan, its cost and the slack it used."""
        if not self.numeric:
            slack = float(sum(np.sum(v.value) for v in lp.slacks)) if lp.slacks else 0.0
            return np.array(lp.U.value, dtype=float), float(lp.problem.value), slack
        _, res, layout = self._numeric_answer
        x = res.x
        a, b = layout["u"]
        U = x[a:b].reshape((self.model_.B_.shape[1], self.horizon), order="F")
        slack = float(sum(np.sum(x[i:j]) for name, (i, j) in layout.items() if name in ("sig", "sig_e", "nu", "sig_T")))
        return U, float(res.objective), slack

    def layer_data(self, layer: str):
        """The problem of ``layer`` (that of :meth:`_layer_problem`, condensed) as numeric data, from numpy.

        This step's numbers (:class:`~controllers.layers.LayerNumbers`: the
        prediction matrices, the condensed cost of :meth:`_set_hessian` /
        :meth:`_set_gradient`, the back-offs, the distances' anchors) handed
        to the layers part (:class:`~controllers.layers.TubeLayers`, which
        documents the decision vector and the rows). With ``vec(S) = free +
        pred vec(U)``, the ``tube-prefix`` layer is the robust one with the
        back-offs the prefix search set (zero after its first ``K`` steps,
        :meth:`_solve_prefix`) and no terminal constraint.

        Returns ``(data, layout)``: :class:`~controllers.solvers.QPData`
        when there is no cone, :class:`~controllers.solvers.ConeData` otherwise.
        """
        return self.tube_layers_.data(layer, self._layer_numbers())

    def _layer_numbers(self) -> LayerNumbers:
        """This step's numbers of the layer problems, from the controller's parameters."""
        conformal = self.tube == "conformal"
        prefix = self.W_pre_ is not None
        terminal = None
        if self.tube == "lipschitz" and self.terminal_feasible_:
            terminal = (self.terminal_set_.sqrt_P(), self.psi_st_.value, self._Wterm_value)
        W = getattr(self, "_W_value", None)
        return LayerNumbers(
            pred=self.pred_.value, free=self.free_.value, hessian=self._Hc, gradient=self.grad_.value,
            cost0=self.cost0_.value,
            gamma=self._gamma_value if conformal else None,
            W=W if (not conformal or self.z_prev_ is not None) else None,
            gamma_pre=self.backoff_pre_.value if prefix and self.backoff_pre_ is not None else None,
            W_pre=self.W_pre_.value if prefix else None,
            z_prev=self.z_prev_.value if conformal and self.z_prev_ is not None else None,
            scale=self.calibrated_tube_.scale_ if conformal and self.z_prev_ is not None else None,
            psi_tr=None if conformal else self.psi_tr_.value, u_tr=None if conformal else self.u_tr_.value,
            terminal=terminal)

    def _before_solve(self, lp: "LayerProblem", psi) -> None:
        """Hook run before each layer's solve (``rkmpc-qp``: warm start)."""

    def _surrogate_value(self, U, lp: "LayerProblem") -> np.ndarray:
        """The surrogate trajectory (N, T+1) of the solved plan ``U``, in numpy."""
        if self.free_ is not None:
            N, T = self.psi0_.shape[0], self.horizon
            return (self.free_.value + self.pred_.value @ U.ravel(order="F")).reshape((N, T + 1), order="F")
        return np.array(lp.S.value, dtype=float)

    def run_info(self) -> dict:
        info = super().run_info()
        # the one-step coverage is counted by the tube in use (its online calibration, or the Lipschitz tube)
        src = getattr(self, "calibration_", None) if self.tube == "conformal" else getattr(self, "lipschitz_tube_", None)
        hits, steps = getattr(src, "coverage_hits", 0), getattr(src, "coverage_steps", 0)
        info.update({
            "L_eps": float(getattr(self, "L_", self.L_offline_)),
            "L_eps_offline": float(self.L_offline_),
            "L_eps_lower": float(self.L_lower_),
            "lipschitz": self.lipschitz,
            "online": self.online,
            "coverage": (hits / steps) if steps else float("nan"),
            "coverage_steps": int(steps),
            "online_points": int(getattr(self, "online_points_", 0)),
            "ridge_final": float(getattr(self, "ridge_online_", self.ridge_)),
            "terminal_feasible": self.terminal_feasible_,
            "tube": self.tube,
            "prediction_skill": float(getattr(self, "prediction_skill_", float("nan"))),
            "model_trusted": bool(getattr(self, "model_trusted_", True)),
        })
        if self.tube == "conformal":
            info.update(self.calibrated_tube_.info())
        if hasattr(self, "A_data_"):
            A = self._A_full()
            info["A_norm_final"] = float(np.linalg.norm(A, 2))
        if self.terminal == "ellipsoid":
            info["terminal_time_s"] = getattr(self, "terminal_time_s_", float("nan"))
            # steps whose terminal certificate was made for a model since refitted (or a smaller L)
            info["terminal_stale_steps"] = int(getattr(self, "terminal_stale_steps_", 0))
        return info
