r"""Calibrated tubes: back-offs from conformal prediction of multi-step residuals along the constraint rows.

The Lipschitz tube of :mod:`rkmpc_bench.controllers.tube` is sound only if
``L`` is a valid Lipschitz constant where the system goes, and an estimate
from data is not (ERRATA 8, 13): measured on the true system its back-offs
held at every step of 82-92 % of the plans on the stress scenarios. This
module calibrates the back-offs instead, so that they hold as often as they
claim.

Predictor and residuals
-----------------------
The plan of the conformal ``rkmpc`` (``tube="conformal"``) is the model's
offset-free prediction from the current lifted state ``Psi_t`` under the
plan's inputs, with the last realised one-step residual ``d_t`` as a constant
disturbance estimate (item 5 of :mod:`~rkmpc_bench.controllers.rkmpc`)::

    S_0 = Psi_t,   S_{j+1} = A S_j + B u_{t+j} + E d_t,   xhat_{t+k|t} = C S_k.

For a constraint row ``p_i`` (row ``i`` of ``P``) and a step ``k = 1..T`` the
residual is ``r_{i,k} = p_i' (x_{t+k} - xhat_{t+k|t})``: only its *upper*
tail matters, since the constraint is ``p_i' x <= q_i``. Bounding each row's
residual directly (not ``||Psi_{t+k} - S_k||`` in the lifted space) keeps a
44-state lifting from inflating the tube (issue: tubes along the rows).

Score (one per plan segment)
----------------------------
A plan is valid when ``r_{i,k} <= Gamma_{i,k}`` for *every* row and step, so
the calibrated object is a whole segment. With the response shape

    sigma_{i,k} = sum_{j<k} || p_i' C A^j E ||,        k = 1..T,

(the back-off of row ``i`` at step ``k`` if the model error had norm 1 at every
step, the model's own response to it as in the Lipschitz tube), the score of a
segment observed for ``K <= T`` steps is

    c = max_{i, k <= K} r_{i,k} / sigma_{i,k},

and the back-offs are ``Gamma_{i,k} = c_hat sigma_{i,k}``: the plan's tube
holds at every row and step exactly when the segment's score is at most
``c_hat``.

Incremental shape (``conformal_shape="incremental"``)
-----------------------------------------------------
The response shape gives every plan the same back-offs, however the plan
moves, and it grows about linearly with ``k``: measured on Duffing case 2
its last steps' back-off (0.8 on ``x_p``) lies below the target, so the plan
cannot end there (README). The prediction error of the offset-free predictor
depends on how far the plan goes. Write the true lifted dynamics in the
model's form, ``Psi_{t+j+1} = A Psi_{t+j} + B u_{t+j} + E eps(z_{t+j})``
with ``z = [Psi; u]`` and ``eps`` the error of the state rows (exact for the
delay liftings, whose other rows are shifts). The predictor uses
``d_t = eps(z_{t-1})``, the residual of the last transition, so

    x_{t+k} - xhat_{t+k|t} = C sum_{j<k} A^(k-1-j) E (eps(z_{t+j}) - eps(z_{t-1})),

and if ``||eps(z) - eps(z')|| <= L ||(z - z') / scale||_inf`` (``scale``: the
per-coordinate standard deviation of the training points,
:func:`data_scale`),

    r_{i,k} <= L sum_{j<k} G_{i,k-1-j} ||(z_{t+j} - z_{t-1}) / scale||_inf,
    G_{i,m} = ||p_i' C A^m E||    (:func:`response_gains`).

The shape replaces the true points ``z_{t+j}`` (unknown when planning) by the
predicted ones ``[S_j; u_{t+j}]`` and adds a floor ``delta0``
(``conformal_floor``, in the same units; default 0.1) for what the bound
does not see (the true point's own deviation from the prediction, noise)::

    sigma_inc_{i,k} = sum_{j<k} G_{i,k-1-j} (delta0 + s_j),
    s_j = ||([S_j; u_{t+j}] - z_{t-1}) / scale||_inf        (:func:`incremental_shape`).

``L`` is not estimated: it is the conformal threshold ``c_hat`` of the
scores ``max_{i,k} r_{i,k} / sigma_inc_{i,k}`` (:func:`incremental_scores`),
so the Lipschitz bound above is a *motivation* for the shape, not an
assumption of the guarantee. In the controller ``s_j`` are decision
variables with ``s_j >= +-((S_j, u_j) - z_{t-1}) / scale`` (linear), and
``Gamma = c_hat (delta0 sigma + W s)`` with ``W >= 0``
(:func:`incremental_weights`): every layer stays a QP, and a plan that stays
near the point where the disturbance was measured (a steady state, a slow
approach) gets back-offs near ``c_hat delta0 sigma``. A segment needs a
previous point: segments at a run's start are not scored, and the closed
loop's first step (no realised residual yet) uses the response shape with its
own threshold and is not certified.

Guarantees and what they rest on
--------------------------------
* **Split / cross conformal (offline).** :func:`calibration_scores` scores the
  training data out of sample: the data are cut into folds (one per
  trajectory, or contiguous blocks of one long trajectory), the model is
  refitted without each fold and scores every segment of the fold.
  :func:`conformal_quantile` returns the ``ceil((n + 1)(1 - alpha))``-th
  smallest of the ``n`` scores (``+inf`` when that rank exceeds ``n``). If the
  new segment's score and the calibration scores are exchangeable, split
  conformal gives ``P(c <= c_hat) >= 1 - alpha`` (marginal coverage, Vovk et
  al.; Lei et al. 2018); with refitted folds (cross-conformal / CV+) the
  guarantee weakens to ``1 - 2 alpha`` (Barber et al. 2021). Two assumptions
  are *not* met in closed loop and are stated here rather than hidden: the
  closed loop leaves the data (no exchangeability), and the training
  segments are at most as long as the trajectories (``N_D = 30`` as 5 x 6:
  ``K <= 6`` while ``T = 10``). Beyond the calibrated length the back-offs
  rest on the shape ``sigma`` (the response tube) scaled by the calibrated
  ``c_hat``: that extrapolation is what stands in for the missing 10-step
  residuals until online data exist.
  The same holds for the incremental shape, whose score is a fixed
  function of the segment (its predicted points, inputs and residuals): the
  choice of ``delta0`` and of the metric is made before the data are seen.
* **Segment length (censoring).** A held-out segment is observed for ``K =
  min(T, steps left in its fold)`` steps, and its score, the max over
  ``k <= K``, is a lower bound of the score the same plan would have over
  ``T`` steps. Pooling every length therefore biases ``c_hat`` low for the
  object it must cover, a whole plan: on i.i.d. per-step ratios with lengths
  1..10 in equal numbers the pooled 95 % quantile covers 91 % of 10-step
  scores (tested), and on Van der Pol (10 x 20 samples, ``T = 20``, seeds
  0-3) the 95 % quantile of all 190 scores was 0.0042-0.0072 against
  0.0067-0.0136 for the empirical one of the 10 segments of 19 steps.
  ``calibration="longest"`` (the default; ``"all"`` the behaviour before)
  keeps the longest segments, as many as a finite ``1 - alpha`` quantile
  needs (:func:`longest_segments`: every segment of length ``>= K*``, at
  least ``ceil((1 - alpha) / alpha)`` of them), *if* their quantile is the
  larger; else every segment. Both are estimates of the whole-plan quantile
  that censoring can only bias low, so the larger is kept and the tube is
  never narrower than with ``"all"``: offline by that choice, and online
  because every segment's pool (with the online scores) stays a floor at the
  same level, also beyond the scores, where a subset's largest score could
  fall below the full pool's (tested). "At the same level" is all it says:
  the level and the tracker follow each run's own misses, so a run can still
  meet a lower threshold at some step than it did with ``"all"`` (measured:
  the quadrotor's seed 8, README). The coverage statement above then
  holds for segments of ``K*`` steps, the closest the data come to a plan;
  beyond ``K*`` the shape extrapolates as before. Where every segment is
  short and the quantile is the largest score anyway (Duffing, ``N_D = 30``
  as 5 x 6: 25 scores, ``c_hat`` their maximum), a subset's quantile cannot
  exceed it and nothing changes.
* **Adaptive conformal inference (online).** :class:`AdaptiveConformal`
  (Gibbs and Candès 2021): after each segment whose ``T`` steps have been
  observed, ``alpha_{t+1} = alpha_t + gamma (alpha - err_t)`` with
  ``err_t = 1`` when that segment's score exceeded the threshold it was
  planned with, and the threshold is the ``1 - alpha_t`` conformal quantile of
  the offline and online scores. Summing the update gives the identity
  ``mean_t err_t - alpha = (alpha_1 - alpha_{n+1}) / (gamma n)`` after ``n``
  updates, so the long-run miscoverage tracks ``alpha`` for *any* sequence of
  scores, exchangeable or not, as long as ``alpha_t`` stays bounded: a
  long-run average, not a per-step guarantee. In ACI as published
  ``alpha_t >= -gamma``, because a level below 0 gives the infinite threshold,
  which cannot miss, and the bound is
  ``(max(alpha_1, 1 - alpha_1) + gamma) / (gamma n)``.
* **The step size** ``gamma`` (``aci_gamma``, default ``"auto"`` =
  ``alpha / (1 - alpha)``, 0.0526 at ``alpha = 0.05``): one miss takes the
  level from ``alpha`` to 0, the edge of what the scores support, and
  ``(1 - alpha) / alpha`` covered segments (19) bring it back. An episode has
  about 70 segments, so a step of 0.005 (the default before) needed ten misses
  before the level had moved by ``alpha``, and the bound above was 2.7, no
  bound at all, within an episode (with it the plans of ``momentum_up``
  held in 90 % of the plans where 95 % were claimed, on seeds 100-119:
  ``rkmpc-aci-before`` in ``results/conformal_variants/duffing``).
* **Widen only** (``aci_narrowing=False``, the default): the level never
  rises above ``alpha``, ``alpha_{t+1} = min(alpha, alpha_t + gamma (alpha -
  err_t))``, so the level never asks for less coverage than offline. (The
  threshold itself can still fall below the offline quantile: the online
  scores join the pool, and small ones lower its ``1 - alpha`` quantile at
  the same level; ``online_scores`` below.) The clipped update is at most
  the unclipped one, so summing it keeps
  ``mean_t err_t - alpha <= (alpha_1 - alpha_{n+1}) / (gamma n)``: the
  bound on miscoverage holds as before, only the one on over-coverage is
  given up. Why: ACI scores a segment along the inputs that were *applied*,
  while a plan's tube must also hold along its own later inputs, which are
  never applied. On the quadrotor the closed-loop segments of seeds 0 and 2
  missed at 0.5 %, so a two-sided level rose to 0.48 and shrank the tube about
  fivefold, and the plans' tubes then held on the true system in only 62.5 %
  and 74 % of their plans (``rkmpc-aci-narrowing``, calibrated on every
  segment; 69 % and 78 % on the longest segments,
  ``results/conformal_variants/quadrotor``; 99.5 % with widen only).
* **Online scores** (``online_scores``). A closed-loop segment's score joins
  the pool once its ``T`` steps are observed (``"pool"``, the default): with
  the offline scores' few dozen and an episode's ~60 online ones, the
  threshold soon is the online scores' quantile. Those are scored along the
  inputs that were applied, re-planned at every step from the measured
  state, while a plan's tube must hold along its own open-loop inputs; where
  the closed loop stays nearer its predictions than an open-loop plan does,
  the pooled threshold falls below what the plans need. ``"widen"`` keeps the
  offline pool at the same level as a floor (``AdaptiveConformal``,
  ``offline_floor``): online scores can then only widen the tube. The
  miscoverage bound above holds for both: the identity is algebra on the
  level, whatever the thresholds, and the floor only raises them, so the
  level's bounds stand; ``"widen"`` also keeps the offline marginal
  statement, at the price of never narrowing where the closed loop is easy.
* **Beyond the largest score** (our extension, counted in the tables as
  ``aci_capped_steps``). When ``1 - alpha_t`` exceeds the finite-sample level
  ``n / (n + 1)`` of the ``n`` scores, ACI's threshold is ``+inf``: an
  infinite back-off, so the robust problem is infeasible and no step would be
  certified until enough covered segments raise ``alpha_t`` again. Here the
  level is then *capped*: the threshold is ``M (1 + ell E)``, with ``M`` the
  largest score seen and ``E`` the excess of that stretch, a quantile
  tracker on the score scale (the P part of conformal PID control,
  Angelopoulos, Candès and Tibshirani 2023, with their scale-adaptive step
  ``ell M``; ``ell`` is ``aci_tracking``, default 0.1, theirs):
  ``E <- max(0, E + err_t - alpha)`` at each update while capped, ``E = 0``
  otherwise. So a capped threshold widens by ``0.095 M`` per further miss and
  narrows by ``0.005 M`` per covered segment. *Guarantee.* If every score is
  at most ``B``: a segment planned with ``E >= E* = (B / M_0 - 1) / ell``
  (``M_0`` the largest offline score, ``M >= M_0``) cannot miss, and at most
  ``T + 1`` segments planned earlier are open, each miss adding less than 1
  to ``E``, so ``E <= E* + T + 1``;
  since clipping at 0 only raises ``E``, the level falls by at most
  ``gamma (E* + T + 1)`` in a capped stretch, so ``alpha_t >= -gamma (E* + T
  + 2)`` and the identity above gives
  ``mean_t err_t <= alpha + (alpha_1 + gamma (E* + T + 2)) / (gamma n)``
  (tested on an adversarial sequence). With ``ell = 0`` the threshold stays at
  ``M`` (the behaviour before) and the level is not bounded below: misses
  beyond the largest score are not counted against anything.

Nothing here is a worst-case certificate: a calibrated tube promises a
frequency, and the runner measures it on the true system (tube validity).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["response_gains", "response_shape", "incremental_weights", "incremental_shape", "scaled_distance",
           "data_scale", "incremental_scores", "heldout_records", "segment_score", "heldout_segments", "calibration_scores", "empirical_shape",
           "conformal_quantile", "longest_segments", "CALIBRATION_SEGMENTS", "ONLINE_SCORES", "AdaptiveConformal", "OnlineCalibration", "CalibratedTube", "CONFORMAL_SHAPES",
           "prediction_skill"]

#: At most this many calibration folds (refits) however many trajectories there are.
MAX_FOLDS = 20


def response_gains(A: np.ndarray, E: np.ndarray, rows: np.ndarray, T: int) -> np.ndarray:
    """``G[i, m] = ||rows_i A^m E||`` for ``m = 0..T-1``, shape ``(n_rows, T)``: row ``i``'s response ``m`` steps after an error."""
    rows = np.asarray(rows, dtype=float)
    AkE = E
    G = np.empty((rows.shape[0], T))
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(T):
            G[:, j] = np.linalg.norm(rows @ AkE, axis=1)
            AkE = A @ AkE
    return np.nan_to_num(G, nan=np.inf, posinf=np.inf)


def response_shape(A: np.ndarray, E: np.ndarray, rows: np.ndarray, T: int) -> np.ndarray:
    """``sigma[i, k-1] = sum_{j<k} ||rows_i A^j E||`` for ``k = 1..T`` (module docstring), shape ``(n_rows, T)``."""
    with np.errstate(invalid="ignore"):
        return np.cumsum(response_gains(A, E, rows, T), axis=1)


def predict_segment(A, B, E, C, psi0, U, d, lifted: bool = False):
    """``xhat_{k}``, ``k = 1..K`` (shape ``(K, n)``) of the offset-free predictor from ``psi0`` under ``U`` (K, m).

    With ``lifted``, also the lifted predictions ``S_j``, ``j = 0..K-1``
    (shape ``(K, N)``; ``S_0 = psi0``), the points at which each input acts.
    """
    S = np.asarray(psi0, dtype=float)
    Ed = E @ np.asarray(d, dtype=float)
    out = np.empty((len(U), C.shape[0]))
    S_at = np.empty((len(U), S.shape[0]))
    with np.errstate(over="ignore", invalid="ignore"):
        for k, u in enumerate(U):
            S_at[k] = S
            S = A @ S + B @ u + Ed
            out[k] = C @ S
    return (out, S_at) if lifted else out


def incremental_weights(G: np.ndarray) -> np.ndarray:
    """The matrix ``W`` of the incremental shape: ``vec_F(sigma_inc - delta0 sigma) = W s`` (see :func:`incremental_shape`).

    Row ``i + n_rows (k - 1)`` (``k = 1..T``, column-major like ``vec`` of
    an ``(n_rows, T)`` array) holds ``G[i, k-1-j]`` in column ``j <= k-1``:
    the response of row ``i`` at step ``k`` to the error of step ``j``.
    Shape ``(n_rows T, T)``, nonnegative.
    """
    n_rows, T = G.shape
    W = np.zeros((n_rows * T, T))
    for k in range(1, T + 1):
        for j in range(k):
            W[n_rows * (k - 1):n_rows * k, j] = G[:, k - 1 - j]
    return W


def incremental_shape(G: np.ndarray, s: np.ndarray, delta0: float) -> np.ndarray:
    """``sigma_inc[i, k-1] = sum_{j<k} G[i, k-1-j] (delta0 + s_j)`` (module docstring, incremental shape).

    ``s`` holds the scaled distances ``s_j`` (length ``>= K``) of the points
    ``z_{t+j}`` at which the inputs act to the point ``z_{t-1}`` where the
    disturbance estimate was measured; the result has as many columns as
    ``s`` (at most ``T``).
    """
    s = np.asarray(s, dtype=float)
    K = s.size
    w = delta0 + s
    out = np.empty((G.shape[0], K))
    for k in range(1, K + 1):
        out[:, k - 1] = G[:, k - 1::-1] @ w[:k] if k > 1 else G[:, 0] * w[0]
    return out


def scaled_distance(Z: np.ndarray, z_prev: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``s_j = ||(Z_j - z_prev) / scale||_inf`` for the rows ``Z_j`` of ``Z`` (the incremental shape's metric)."""
    return np.max(np.abs((np.atleast_2d(Z) - z_prev) / scale), axis=1)


def segment_score(residuals: np.ndarray, sigma: np.ndarray) -> float:
    """``max_{i,k<=K} r_{i,k} / sigma_{i,k}`` for residuals of shape ``(K, n_rows)`` and the shape ``(n_rows, T)``."""
    R = np.asarray(residuals, dtype=float)
    if R.size == 0:
        return -np.inf
    K = R.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = R / sigma[:, :K].T
    ratio = np.where(np.isfinite(ratio), ratio, np.where(R > 0, np.inf, -np.inf))
    return float(np.max(ratio))


def _folds(traj_ids: np.ndarray, T: int) -> list[np.ndarray]:
    """Row masks of the calibration folds (module docstring): whole trajectories, else contiguous blocks."""
    ids = np.unique(traj_ids)
    n_rows = traj_ids.size
    if ids.size >= 5:
        groups = np.array_split(ids, min(ids.size, MAX_FOLDS))
        return [np.isin(traj_ids, g) for g in groups]
    block = max(T, math.ceil(n_rows / 10))
    masks = []
    for tid in ids:
        rows = np.flatnonzero(traj_ids == tid)
        for start in range(0, rows.size, block):
            m = np.zeros(n_rows, dtype=bool)
            m[rows[start:start + block]] = True
            masks.append(m)
    return masks if len(masks) >= 2 else []


def heldout_segments(model, ridge: float, T: int, lifted: bool = False):
    """Yield ``(idx, xhat)`` for every held-out segment of the training data (the folds of :func:`_folds`).

    For each fold the model is refitted without it (same ridge); every
    transition of the fold starts a segment of ``K = min(T, steps left in the
    fold)`` transitions (row indices ``idx`` of the model's training rows),
    predicted by the fold's model with the offset-free predictor (the fold's
    one-step residual of the previous transition as the disturbance, 0 at a
    run's start): ``xhat`` has shape ``(K, n)`` and is compared with
    ``model.x_next_train_[idx]``. Nothing is yielded with fewer than two folds.
    With ``lifted``, ``(idx, xhat, S, prev)`` is yielded: the lifted
    predictions at which the inputs act (:func:`predict_segment`) and the
    training row of the previous transition, whose residual is the
    disturbance estimate (``-1`` at a run's start, where it is 0).
    """
    psi, u, x_next = model.psi_train_, model.u_train_, model.x_next_train_
    ids = model.trajectory_ids_
    N = psi.shape[1]
    Z = np.hstack([psi, u])
    C, E = model.C_, model.E_
    for mask in _folds(ids, T):
        train = ~mask
        Zt, Yt = Z[train], x_next[train]
        G = Zt.T @ Zt + ridge * np.eye(Z.shape[1])
        try:
            Wt = np.linalg.solve(G, Zt.T @ Yt) if ridge > 0 else np.linalg.lstsq(Zt, Yt, rcond=None)[0]
        except np.linalg.LinAlgError:
            Wt = np.linalg.lstsq(Zt, Yt, rcond=None)[0]
        A_data, B_data = Wt[:N].T, Wt[N:].T
        A, B, _ = model.lifting_.assemble(A_data, B_data)
        rows = np.flatnonzero(mask)
        # contiguous runs of the fold within one trajectory
        runs = np.split(rows, np.flatnonzero((np.diff(rows) != 1) | (np.diff(ids[rows]) != 0)) + 1)
        for run in runs:
            one_step = x_next[run] - psi[run] @ A_data.T - u[run] @ B_data.T   # residual of each transition
            for a in range(run.size):
                idx = run[a:a + min(T, run.size - a)]
                d = one_step[a - 1] if a > 0 else np.zeros(C.shape[0])        # offset known at that time
                with np.errstate(over="ignore", invalid="ignore"):
                    pred = predict_segment(A, B, E, C, psi[idx[0]], u[idx], d, lifted=lifted)
                yield (idx, *pred, run[a - 1] if a > 0 else -1) if lifted else (idx, pred)


def heldout_records(model, ridge: float, T: int) -> list:
    """Every held-out segment of :func:`heldout_segments` with ``lifted=True``, as a list: the folds refitted once.

    :func:`calibration_scores`, :func:`incremental_scores` and
    :func:`prediction_skill` take it as ``segments`` so that one fit refits
    its folds once, not once per consumer.
    """
    return list(heldout_segments(model, ridge, T, lifted=True))


def calibration_scores(model, P: np.ndarray, ridge: float, T: int, sigma: np.ndarray, shape: str = "response",
                       return_shape: bool = False, segments: list | None = None):
    """Out-of-sample segment scores of the training data (cross-conformal, module docstring).

    Parameters
    ----------
    model : rkmpc_bench.koopman.KoopmanModel
        The fitted model (its lifted training rows, trajectory ids and lifting are used).
    P : ndarray (n_s, n)
        Constraint rows.
    ridge : float
        Ridge of each fold's refit (the model's own).
    T : int
        Horizon: segments are scored for ``K = min(T, steps left in the fold)`` steps.
    sigma : ndarray (n_s, T)
        The response shape of the full model (:func:`response_shape`).
    segments : list, optional
        The held-out segments (:func:`heldout_records`), computed when not given.

    Returns
    -------
    ndarray
        One score per training transition that starts a segment; empty with
        fewer than two folds.
    """
    x_next = model.x_next_train_
    segments = heldout_records(model, ridge, T) if segments is None else segments
    residuals = [(x_next[idx] - xhat) @ P.T for idx, xhat, _, _ in segments]
    if shape == "empirical" and residuals:
        sigma = empirical_shape(residuals, sigma)
    scores = [segment_score(R, sigma) for R in residuals]
    return (np.asarray(scores, dtype=float), sigma) if return_shape else np.asarray(scores, dtype=float)


def data_scale(model) -> np.ndarray:
    """Per-coordinate standard deviation of the training points ``[Psi; u]`` (1 where constant): the incremental metric's units."""
    scale = np.std(np.hstack([model.psi_train_, model.u_train_]), axis=0)
    return np.where(scale > 0, scale, 1.0)


def incremental_scores(model, P: np.ndarray, ridge: float, T: int, G: np.ndarray, scale: np.ndarray,
                       delta0: float, segments: list | None = None) -> np.ndarray:
    """Out-of-sample segment scores under the incremental shape (module docstring), one per segment with a predecessor.

    As :func:`calibration_scores`, with each segment's own shape
    :func:`incremental_shape` from the scaled distances of its predicted
    points ``[S_j; u_{t+j}]`` to the previous training point (whose residual
    is the disturbance estimate). Segments at a run's start have no such
    point and are not scored (the closed loop does not certify its first
    step either).
    """
    Z = np.hstack([model.psi_train_, model.u_train_])
    x_next, u = model.x_next_train_, model.u_train_
    scores = []
    for idx, xhat, S, prev in (heldout_records(model, ridge, T) if segments is None else segments):
        if prev < 0:
            continue
        s = scaled_distance(np.hstack([S, u[idx]]), Z[prev], scale)
        sig = incremental_shape(G, s, delta0)
        scores.append(segment_score((x_next[idx] - xhat) @ P.T, sig))
    return np.asarray(scores, dtype=float)


#: Fewest calibration residuals at a step ``k`` for its empirical scale (beyond: extrapolated).
MIN_SHAPE_SAMPLES = 5


def empirical_shape(residuals: list, sigma: np.ndarray, q: float = 0.9) -> np.ndarray:
    """A shape from the residuals themselves: the ``q``-quantile of ``|r_{i,k}|`` per row and step.

    Measured on the paper's Duffing data, the held-out residuals of the
    offset-free predictor hardly grow with ``k`` (their 90% quantile is about
    the same at ``k = 1`` and ``k = 6``), while the response shape ``sigma``
    grows about linearly, so a tube scaled by ``sigma`` is set by its first
    steps and is several times too wide at the last ones. This shape follows
    the data where at least :data:`MIN_SHAPE_SAMPLES` residuals exist and,
    beyond the calibrated length, grows from its last calibrated value as the
    model's response does (``sigma[:, k] / sigma[:, K]``): no extrapolation
    the data do not support is made flatter than the model's own. The shape is
    estimated on the same folds as the scores (a mild reuse of the data that
    split conformal, strictly, would forbid; said here and in the README).
    """
    T = sigma.shape[1]
    n_rows = sigma.shape[0]
    out = np.array(sigma, dtype=float)
    K = 0
    for k in range(T):
        vals = [np.abs(R[k]) for R in residuals if R.shape[0] > k]
        if len(vals) < MIN_SHAPE_SAMPLES:
            break
        out[:, k] = np.quantile(np.array(vals), q, axis=0)
        K = k + 1
    if K == 0:
        return np.array(sigma, dtype=float)
    out[:, :K] = np.maximum.accumulate(out[:, :K], axis=1)   # nondecreasing over the calibrated steps
    if K < T:
        with np.errstate(divide="ignore", invalid="ignore"):
            growth = np.where(sigma[:, K - 1:K] > 0, sigma[:, K:] / sigma[:, K - 1:K], 1.0)
        out[:, K:] = out[:, K - 1:K] * growth
    floor = 1e-6 * np.maximum(sigma, 1e-12)
    out = np.maximum(out, floor)   # never zero
    return out.reshape(n_rows, T)


#: Which held-out segments calibrate the threshold: the longest ones (default) or every one (the behaviour before).
CALIBRATION_SEGMENTS = ("longest", "all")

#: What the closed loop's segment scores do to the threshold: join the pool (may narrow it) or only widen it.
ONLINE_SCORES = ("pool", "widen")


def longest_segments(lengths, alpha: float) -> np.ndarray:
    """Mask of the segments that calibrate under ``calibration="longest"`` (module docstring, segment length).

    The longest segments, as many as a finite ``1 - alpha`` conformal
    quantile needs: every segment of length ``>= K*``, with ``K*`` the
    largest length that at least ``ceil((1 - alpha) / alpha)`` segments
    reach (19 at ``alpha = 0.05``). With fewer segments than that in all,
    every one (their quantile is then infinite anyway, or the tracker's cap).
    """
    lengths = np.asarray(lengths, dtype=int)
    n_min = math.ceil((1.0 - alpha) / alpha - 1e-9)
    for K in np.unique(lengths)[::-1]:
        keep = lengths >= K
        if keep.sum() >= n_min:
            return keep
    return np.ones(lengths.shape, dtype=bool)


def conformal_quantile(scores, alpha: float) -> float:
    """The ``ceil((n + 1)(1 - alpha))``-th smallest score (``+inf`` if that rank exceeds ``n`` or ``alpha <= 0``)."""
    s = np.sort(np.asarray(scores, dtype=float))
    n = s.size
    if alpha >= 1:
        return -np.inf
    if alpha <= 0 or n == 0:
        return np.inf
    rank = math.ceil((n + 1) * (1 - alpha))
    return float(s[rank - 1]) if rank <= n else np.inf


@dataclass
class AdaptiveConformal:
    """Adaptive conformal inference on segment scores (module docstring).

    Parameters
    ----------
    alpha : float
        Target miscoverage (share of plans whose tube may fail), in (0, 1).
    gamma : float
        Step size of the level update (>= 0; 0: plain split conformal).
    scores : array_like
        Offline calibration scores; online scores are appended.
    tracking : float
        ``ell``: the relative step of the quantile tracker beyond the largest
        score (module docstring; 0: the threshold stays at the largest score).
    widen_only : bool
        Keep ``alpha_t <= alpha`` (module docstring; False: ACI as published).
    reference : array_like, optional
        A second pool's offline scores (every held-out segment, when
        ``scores`` are the longest ones; module docstring, segment length):
        online scores join it too, and the threshold is never below the one
        this pool gives at the same level, capped or not.
    offline_floor : bool
        Keep the threshold at or above the one the offline scores alone give
        at the same level (module docstring, online scores): online scores can
        then only widen the tube. False (default): they join the pool and may
        narrow it.

    Attributes
    ----------
    alpha_t : float
        The current level.
    excess : float
        ``E``: the tracker's excess in the current capped stretch (0 when not capped).
    capped : bool
        Whether the level is beyond the scores' finite-sample level.
    """

    alpha: float
    gamma: float
    scores: list = field(default_factory=list)
    tracking: float = 0.0
    widen_only: bool = False
    alpha_t: float = float("nan")
    updates: int = 0
    misses: int = 0
    excess: float = 0.0
    reference: list | None = None
    offline_floor: bool = False

    def __post_init__(self):
        self.scores = [float(s) for s in self.scores]
        self._offline = len(self.scores)
        if self.reference is not None:
            self.reference = [float(s) for s in self.reference]
            self._reference_offline = len(self.reference)
        self.alpha_t = self.alpha
        self._refresh()

    def _pool_threshold(self, scores) -> tuple[float, bool]:
        """``(threshold, capped)`` of one pool at the current level: its quantile, or ``M (1 + ell E)`` beyond it."""
        q = conformal_quantile(scores, self.alpha_t)
        capped = bool(not np.isfinite(q) and q > 0 and scores)
        return (float(np.max(scores)) * (1.0 + self.tracking * self.excess) if capped else q), capped

    def _refresh(self) -> None:
        self._threshold, self.capped = self._pool_threshold(self.scores)
        if self.reference is not None:
            # the reference pool holds the same online scores and more offline ones, so it is capped only when
            # this pool is: E stays this pool's tracker
            self._threshold = max(self._threshold, self._pool_threshold(self.reference)[0])
        if self.offline_floor:
            # the offline pools alone, at the same level: a subset of the pool, so capped whenever it is, and the
            # tracker E is the pool's (0 while the pool is not capped: the floor is then the offline maximum)
            self._threshold = max(self._threshold, self._pool_threshold(self.scores[:self._offline])[0])
            if self.reference is not None:
                self._threshold = max(self._threshold,
                                      self._pool_threshold(self.reference[:self._reference_offline])[0])

    @property
    def threshold(self) -> float:
        """``c_hat_t``: the ``1 - alpha_t`` conformal quantile of the scores so far (``M (1 + ell E)`` when capped)."""
        return self._threshold

    def record(self, covered: bool) -> None:
        """The level update of one segment, ``alpha_{t+1} = alpha_t + gamma (alpha - err_t)``, and the tracker's excess."""
        err = 0.0 if covered else 1.0
        self.excess = max(0.0, self.excess + err - self.alpha) if self.capped else 0.0
        self.alpha_t = self.alpha_t + self.gamma * (self.alpha - err)
        if self.widen_only:
            self.alpha_t = min(self.alpha_t, self.alpha)
        self.updates += 1
        self.misses += int(not covered)
        self._refresh()

    def add_score(self, score: float, replace: int | None = None) -> int:
        """Add a segment's score to the pool (or overwrite entry ``replace``); return its index."""
        if replace is None:
            self.scores.append(float(score))
            replace = len(self.scores) - 1
            if self.reference is not None:
                self.reference.append(float(score))
        else:
            self.scores[replace] = float(score)
            if self.reference is not None:
                self.reference[replace - self._offline + self._reference_offline] = float(score)
        self._refresh()
        return replace

    def update(self, score: float, threshold_used: float) -> bool:
        """Record a completed segment's score; return whether it was covered by ``threshold_used``."""
        covered = bool(score <= threshold_used)
        self.add_score(score)
        self.record(covered)
        return covered



@dataclass
class _Segment:
    """One plan's segment, scored as the states after it arrive (:class:`OnlineCalibration`)."""

    S: np.ndarray            # the predicted lifted state, advanced one step per score
    Ed: np.ndarray           # E d_t: the disturbance estimate the plan was made with
    A: np.ndarray
    B: np.ndarray
    sigma: np.ndarray        # the response shape at planning time (response / empirical shapes)
    c: float                 # the threshold the plan was made with
    k: int = 0               # steps scored so far
    score: float = -np.inf   # running score: max over the rows and steps so far
    slot: int | None = None  # index of its score in ACI's pool once it entered (at a miss or at completion)
    z_prev: np.ndarray | None = None   # incremental shape: the point where d_t was measured
    gains: np.ndarray | None = None    # incremental shape: G of the model at planning time
    w: list | None = None              # incremental shape: delta0 + s_j of the inputs applied so far


class OnlineCalibration:
    """The calibrated tube in closed loop: open plan segments, their scores, ACI's level and the one-step coverage.

    The online half of ``tube="conformal"`` (the module docstring's adaptive
    conformal inference), one part with one contract:

    * :meth:`open` at every step the controller plans: the segment of this
      step's plan, from its lifted state, model, disturbance estimate, shape
      and the threshold it was planned with (or no segment: an episode's
      first step under the incremental shape, which has no previous point);
    * :meth:`score` at every new state ``x`` (after the input ``u`` of the
      last step acted): every open segment's prediction advances one step
      under ``u`` and its residuals ``p_i'(x - xhat)`` update its running
      score (:func:`segment_score`, incrementally). A segment counts as
      *missed* for adaptive conformal inference at the first step its score
      exceeds the threshold it was planned with (its partial score, a lower
      bound of the full one, enters the pool then and is replaced by the full
      score when the segment completes), and as *covered* when it completes
      its ``T`` steps without a miss: failures are reported as soon as they
      happen, not ``T`` steps later.

    Parameters
    ----------
    aci : AdaptiveConformal
        The level and the pool of scores (offline scores first).
    P, C : ndarray
        The constraint rows and the output map of the lifted state.
    horizon : int
        ``T``: a segment completes after ``T`` scored steps.
    floor : float, optional
        ``delta0`` of the incremental shape.
    scale : ndarray, optional
        The data scale of the incremental shape's distances (:func:`data_scale`); ``None``: a fixed shape.

    Attributes
    ----------
    coverage_hits, coverage_steps : int
        One-step coverage: steps whose one-step residuals stayed within ``c sigma_{i,1}`` of their segment.
    capped_steps : int
        Steps planned while ACI's threshold was capped (module docstring).
    """

    def __init__(self, aci: AdaptiveConformal, P, C, horizon: int, floor: float | None = None, scale=None):
        self.aci, self.P, self.C, self.horizon = aci, P, C, int(horizon)
        self.floor, self.scale = floor, scale
        self._open: list[_Segment] = []
        self._pending: _Segment | None = None   # this step's segment: scored from the next state on
        self.coverage_hits = self.coverage_steps = self.capped_steps = 0

    def open(self, psi=None, *, A=None, B=None, Ed=None, sigma=None, c=float("nan"), z_prev=None, gains=None) -> None:
        """Open the segment of this step's plan (``psi=None``: none this step); see the class docstring.

        ``z_prev`` and ``gains`` are given with the incremental shape: the
        segment's shape is then built as its inputs arrive.
        """
        self.capped_steps += int(self.aci.capped)
        if psi is None:
            self._pending = None
            return
        seg = _Segment(S=psi, Ed=Ed, A=A, B=B, sigma=sigma, c=c)
        if z_prev is not None:
            seg.z_prev, seg.gains, seg.w = z_prev, gains, []
        self._pending = seg

    def score(self, x, u) -> None:
        """Score every open segment at the new state ``x``, reached under the input ``u`` (class docstring)."""
        if self._pending is not None:
            self._open.append(self._pending)
            self._pending = None
        P, C = self.P, self.C
        aci, T = self.aci, self.horizon
        keep = []
        for seg in self._open:
            if seg.w is not None:   # incremental shape: delta0 + the distance of the point where this input acted
                seg.w.append(self.floor + scaled_distance(np.concatenate([seg.S, u]), seg.z_prev, self.scale)[0])
            seg.S = seg.A @ seg.S + seg.B @ u + seg.Ed
            k = seg.k = seg.k + 1
            r = P @ (x - C @ seg.S)
            sig = seg.sigma[:, k - 1] if seg.w is None else seg.gains[:, k - 1::-1] @ np.asarray(seg.w)
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(sig > 0, r / sig, np.where(r > 0, np.inf, -np.inf))
            seg.score = max(seg.score, float(np.max(ratio)))
            if k == 1 and np.isfinite(seg.c):
                self.coverage_steps += 1
                self.coverage_hits += int(np.all(r <= seg.c * sig + 1e-12))
            if seg.slot is None and seg.score > seg.c:     # missed: report now
                aci.record(False)
                seg.slot = aci.add_score(seg.score)
            if k >= T:
                if seg.slot is None:
                    aci.record(True)
                aci.add_score(seg.score, replace=seg.slot)
            else:
                keep.append(seg)
        self._open = keep



#: The shapes of the calibrated tube: fixed per row and step, or growing with the plan's distance.
CONFORMAL_SHAPES = ("response", "empirical", "incremental")


class CalibratedTube:
    """The calibrated tube of ``rkmpc`` (``tube="conformal"``) as one part: the back-off *values* and their calibration.

    The controller's formulation turns the values into constraints (``X +
    Gamma <= q`` with ``Gamma = gamma + W s``); this part decides them, with
    one contract:

    * :meth:`fit` -- offline: the calibration scores of the held-out training
      segments and their conformal quantile (the module docstring's split /
      cross conformal), for the shape in use;
    * :meth:`reset` -- an episode starts: adaptive conformal inference from
      the offline scores and a fresh :class:`OnlineCalibration`;
    * :meth:`refresh` -- the model changed: the shape's gains for the new ``A``;
    * :meth:`backoff` -- the values for this step: the constant part
      ``gamma (n_s, T)`` and, with the incremental shape, the weights
      ``W (n_s T, T)`` of the distances ``s``, from the current threshold;
    * :meth:`info` -- the per-run figures.

    Parameters
    ----------
    alpha : float
        Target miscoverage (share of plans whose tube may fail).
    aci_gamma : float or "auto"
        Step size of adaptive conformal inference (0: split conformal only;
        ``"auto"``: ``alpha / (1 - alpha)``, module docstring).
    shape : {"incremental", "response", "empirical"}
        The shape of the back-offs (module docstring).
    floor : float
        ``delta0`` of the incremental shape.
    aci_tracking : float
        ``ell``: the relative step of the threshold beyond the largest score (module docstring).
    aci_narrowing : bool
        Let the level rise above ``alpha`` (ACI as published); default False: widen only (module docstring).
    calibration : {"longest", "all"}
        Which held-out segments calibrate the threshold (module docstring, segment length).
    online_scores : {"pool", "widen"}
        What the closed loop's segment scores do (module docstring, online
        scores): join the pool, which may narrow the threshold below the
        offline one (``"pool"``, default), or only widen it (``"widen"``: the
        offline pool at the same level is a floor).

    Attributes
    ----------
    scores_ : ndarray
        Offline calibration scores.
    threshold_ : float
        Their ``1 - alpha`` conformal quantile (the offline ``c_hat``).
    calibration_length_ : int
        The shortest held-out segment among those that calibrate (``calibration``, module docstring).
    reference_scores_ : ndarray or None
        Every held-out segment's score when the longest ones calibrate (else
        None): online, the threshold never falls below the one they give at
        the same level (:class:`AdaptiveConformal`, ``reference``).
    first_step_threshold_ : float
        Incremental shape: the response shape's threshold, for an episode's
        first step (no realised residual, no previous point yet).
    scale_ : ndarray
        Incremental shape: the data scale of the distances (:func:`data_scale`).
    gains_, sigma_ : ndarray (n_s, T)
        The response gains ``G`` and the shape ``sigma`` of the current model.
    W_inc_ : ndarray (n_s T, T)
        Incremental shape: :func:`incremental_weights` of ``gains_``.
    c_hat_ : float
        The threshold of the last :meth:`backoff` (ACI's, before the first-step substitute).
    aci_ : AdaptiveConformal
    calibration_ : OnlineCalibration
    """

    def __init__(self, alpha: float = 0.05, aci_gamma="auto", shape: str = "incremental", floor: float = 0.1,
                 aci_tracking: float = 0.1, aci_narrowing: bool = False, calibration: str = "longest",
                 online_scores: str = "pool"):
        if shape not in CONFORMAL_SHAPES:
            raise ValueError(f"conformal_shape: expected one of {list(CONFORMAL_SHAPES)}, got {shape!r}")
        if calibration not in CALIBRATION_SEGMENTS:
            raise ValueError(f"conformal_calibration: expected one of {list(CALIBRATION_SEGMENTS)}, got {calibration!r}")
        if online_scores not in ONLINE_SCORES:
            raise ValueError(f"online_scores: expected one of {list(ONLINE_SCORES)}, got {online_scores!r}")
        self.alpha, self.aci_gamma, self.shape, self.floor = alpha, aci_gamma, shape, floor
        self.aci_tracking, self.aci_narrowing, self.calibration = aci_tracking, aci_narrowing, calibration
        self.online_scores = online_scores

    @property
    def gamma(self) -> float:
        """The step size in use: ``aci_gamma``, or ``alpha / (1 - alpha)`` for ``"auto"``."""
        return self.alpha / (1.0 - self.alpha) if self.aci_gamma == "auto" else float(self.aci_gamma)

    @property
    def incremental(self) -> bool:
        """Whether the back-offs grow with the plan's distance (``W s``), i.e. the incremental shape."""
        return self.shape == "incremental"

    def fit(self, model, P, ridge: float, horizon: int, segments=None) -> "CalibratedTube":
        """Calibrate on the held-out segments of ``model``'s training data (:func:`heldout_records`)."""
        m, T = model, int(horizon)
        self.horizon = T
        rows = P @ m.C_
        G = response_gains(m.A_, m.E_, rows, T)
        sigma = np.cumsum(G, axis=1)                                # response_shape
        segments = heldout_records(m, ridge, T) if segments is None else segments
        shape = "response" if self.incremental else self.shape
        scores, self.empirical_shape_ = calibration_scores(m, P, ridge, T, sigma, shape=shape, return_shape=True,
                                                           segments=segments)
        lengths = np.array([len(idx) for idx, *_ in segments], dtype=int)
        if self.incremental:
            # the first step of an episode has no realised residual: the response shape's threshold serves it
            self.first_step_threshold_ = conformal_quantile(self._calibrating(scores, lengths)[0], self.alpha)
            self.scale_ = data_scale(m)
            scores = incremental_scores(m, P, ridge, T, G, self.scale_, self.floor, segments=segments)
            lengths = np.array([len(idx) for idx, _, _, prev in segments if prev >= 0], dtype=int)
        self.scores_, self.calibration_length_ = self._calibrating(scores, lengths)
        # the longest segments' pool keeps every segment's as its online floor (AdaptiveConformal.reference)
        self.reference_scores_ = np.asarray(scores, dtype=float) if self.scores_.size < np.size(scores) else None
        self.threshold_ = conformal_quantile(self.scores_, self.alpha)
        return self

    def _calibrating(self, scores, lengths) -> tuple[np.ndarray, int]:
        """The scores that calibrate (``calibration``, module docstring) and the shortest length among them (0: none).

        ``"longest"``: the scores of :func:`longest_segments` if their
        ``1 - alpha`` quantile exceeds that of every score, else every score
        (never a narrower threshold than ``"all"``).
        """
        scores = np.asarray(scores, dtype=float)
        keep = np.ones(scores.shape, dtype=bool)
        if self.calibration == "longest" and scores.size:
            longest = longest_segments(lengths, self.alpha)
            if conformal_quantile(scores[longest], self.alpha) > conformal_quantile(scores, self.alpha):
                keep = longest
        return scores[keep], int(lengths[keep].min()) if keep.any() else 0

    def reset(self, P, C) -> None:
        """Start an episode: ACI from the offline scores, no open segment."""
        reference = self.reference_scores_
        self.aci_ = AdaptiveConformal(self.alpha, self.gamma, self.scores_, tracking=self.aci_tracking,
                                      widen_only=not self.aci_narrowing,
                                      reference=None if reference is None else list(reference),
                                      offline_floor=self.online_scores == "widen")
        self.calibration_ = OnlineCalibration(self.aci_, P, C, self.horizon,
                                              floor=self.floor if self.incremental else None,
                                              scale=self.scale_ if self.incremental else None)

    def refresh(self, A, E, rows) -> None:
        """The shape of the model ``(A, E)`` along ``rows = P C`` (the empirical shape stays the one fitted)."""
        if self.shape == "empirical":
            self.sigma_ = self.empirical_shape_
            return
        self.gains_ = response_gains(A, E, rows, self.horizon)
        self.sigma_ = np.cumsum(self.gains_, axis=1)
        if self.incremental:
            self.W_inc_ = incremental_weights(self.gains_)

    def backoff(self, incremental_now: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """``(gamma, W)``: ``Gamma = gamma + W s``, from the current threshold (finite, capped at 1e12 for solvers).

        With the incremental shape and a previous point (``incremental_now``)
        ``gamma = c_hat delta0 sigma`` and ``W = c_hat W_inc``; at an episode's
        first step (no previous point) the response shape with its own
        calibrated threshold stands in (``W = 0``; that step is not
        certified). Other shapes: ``gamma = c_hat sigma``, ``W = None``.
        """
        c_hat = self.aci_.threshold
        self.c_hat_ = c_hat
        if self.incremental and not incremental_now:
            c_hat = self.first_step_threshold_
        factor = self.floor if incremental_now else 1.0
        with np.errstate(invalid="ignore", over="ignore"):
            gamma = (np.maximum(c_hat, 0.0) * factor * self.sigma_ if np.isfinite(c_hat)
                     else np.full_like(self.sigma_, 1e12))
        gamma = np.clip(np.nan_to_num(gamma, nan=1e12, posinf=1e12), 0.0, 1e12)
        if not self.incremental:
            return gamma, None
        W = self.W_inc_ * max(c_hat, 0.0) if incremental_now and np.isfinite(c_hat) else np.zeros_like(self.W_inc_)
        return gamma, np.clip(np.nan_to_num(W, nan=1e12, posinf=1e12), 0.0, 1e12)

    def info(self) -> dict:
        """Per-run figures: calibration size, offline and final thresholds and levels, ACI's misses and caps."""
        aci = getattr(self, "aci_", None)
        cal = getattr(self, "calibration_", None)
        return {
            "alpha": self.alpha,
            "aci_gamma": self.gamma,
            "calibration_scores": int(np.size(self.scores_)),
            "c_hat_offline": float(self.threshold_),
            "c_hat_final": float(aci.threshold) if aci is not None else float("nan"),
            "alpha_final": float(aci.alpha_t) if aci is not None else float("nan"),
            "aci_updates": int(aci.updates) if aci is not None else 0,
            "aci_miss_rate": (aci.misses / aci.updates) if aci is not None and aci.updates else float("nan"),
            "aci_capped_steps": int(cal.capped_steps) if cal is not None else 0,
        }


def prediction_skill(model, ridge: float, T: int, segments: list | None = None) -> float:
    """Held-out multi-step skill of the model against persistence: ``RMS(model) / RMS(persistence)``.

    On the same held-out folds as :func:`calibration_scores`, every segment of
    up to ``T`` steps is predicted by the fold's model (the offset-free
    predictor of the module docstring) and by persistence (``xhat_{t+k} =
    x_t``); both errors are scaled per state by the data's standard deviation
    and pooled over all segments and steps. A ratio above 1 means the model
    predicts its own held-out data worse than doing nothing would: it is not
    to be trusted anywhere, which is what ``rkmpc``'s ``untrusted="auto"``
    tests (no threshold to tune). NaN with fewer than two folds.
    """
    psi, x_next = model.psi_train_, model.x_next_train_
    n = model.C_.shape[0]
    scale = np.std(np.vstack([psi[:, :n], x_next]), axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    num = den = 0.0
    seen = False
    for idx, xhat, _, _ in (heldout_records(model, ridge, T) if segments is None else segments):
        seen = True
        with np.errstate(over="ignore", invalid="ignore"):
            e = (x_next[idx] - xhat) / scale
            num += float(np.sum(e * e))
        p = (x_next[idx] - psi[idx[0], :n]) / scale
        den += float(np.sum(p * p))
    if not seen:
        return float("nan")
    if not np.isfinite(num):
        return float("inf")
    return float(np.sqrt(num / den)) if den > 0 else float("inf")
