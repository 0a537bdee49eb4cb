"""Calibrated tubes: conformal quantiles, adaptive conformal inference, the conformal rkmpc and its accounting."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rkmpc_bench.config import parse_experiment
from rkmpc_bench.controllers.conformal import (AdaptiveConformal, OnlineCalibration, conformal_quantile,
                                               response_shape, segment_score)
from rkmpc_bench.controllers.registry import make_controller
from rkmpc_bench.metrics import certified_metrics
from rkmpc_bench import run_experiment


def test_split_conformal_quantile_has_marginal_coverage_on_iid_scores():
    """P(new <= q) >= 1 - alpha, and at most 1 - alpha + 1/(n + 1), for exchangeable (here i.i.d.) scores."""
    rng = np.random.default_rng(0)
    for n, alpha in ((19, 0.05), (30, 0.05), (100, 0.1)):
        trials = 20000
        cal = rng.standard_exponential((trials, n))
        new = rng.standard_exponential(trials)
        q = np.array([conformal_quantile(c, alpha) for c in cal])
        cover = float(np.mean(new <= q))
        half = 3 * np.sqrt(0.25 / trials)
        assert cover >= 1 - alpha - half
        assert cover <= 1 - alpha + 1 / (n + 1) + half


def test_truncated_segments_bias_the_threshold_low_and_the_longest_restore_coverage():
    """A segment cut short scores the max over fewer steps, a lower bound of a whole plan's score: mixing lengths
    under-covers whole plans; the longest segments (as many as a finite quantile needs) cover them (segment length)."""
    from rkmpc_bench.controllers.conformal import longest_segments
    rng = np.random.default_rng(1)
    T, per_length, alpha, trials = 10, 40, 0.05, 4000
    lengths = np.repeat(np.arange(1, T + 1), per_length)              # 40 segments of each length 1..T
    keep = longest_segments(lengths, alpha)
    assert keep.sum() == per_length and (lengths[keep] == T).all()  # 40 >= 19 of the full length
    ratios = rng.standard_exponential((trials, lengths.size, T))      # stationary per-step ratios
    steps = np.arange(T)[None, None, :] < lengths[None, :, None]
    cal = np.where(steps, ratios, -np.inf).max(axis=2)                # each segment's score over its own steps
    new = rng.standard_exponential((trials, T)).max(axis=1)           # a whole plan's score
    q_all = np.array([conformal_quantile(c, alpha) for c in cal])
    q_long = np.array([conformal_quantile(c[keep], alpha) for c in cal])
    half = 3 * np.sqrt(0.25 / trials)
    assert np.mean(new <= q_all) < 1 - alpha - 0.025                 # 0.91 here: the bias is real
    assert np.mean(new <= q_long) >= 1 - alpha - half
    # fewer long segments than a finite quantile needs: the next length down joins them; too few in all: every one
    assert longest_segments([5] * 10 + [4] * 10 + [1] * 30, alpha).sum() == 20
    assert longest_segments([3] * 5 + [2] * 5, alpha).all()


def test_aci_reference_pool_is_a_floor_at_every_level():
    """With the longest segments' pool, every segment's pool (with the same online scores) is a floor at the same
    level, capped or not; without it a subset's largest score can leave the threshold below the full pool's."""
    rng = np.random.default_rng(3)
    full = rng.standard_exponential(60)
    sub = np.sort(full)[:25]                                   # a subset without the full pool's largest scores
    kw = dict(alpha=0.05, gamma=0.05 / 0.95, tracking=0.1, widen_only=True)
    floored = AdaptiveConformal(scores=sub, reference=full, **kw)
    bare = AdaptiveConformal(scores=sub, **kw)
    every = AdaptiveConformal(scores=full, **kw)
    below = 0
    for _ in range(300):
        assert floored.threshold >= every.threshold - 1e-12
        below += bare.threshold < every.threshold - 1e-12
        score = float(rng.standard_exponential() * 1.3)           # a slightly shifted closed loop
        covered = score <= floored.threshold                      # one sequence of misses: the same level in all three
        for aci in (floored, bare, every):
            aci.add_score(score)
            aci.record(covered)
    assert below > 0


def test_aci_offline_floor_lets_online_scores_only_widen():
    """``offline_floor``: closed-loop scores smaller than the offline ones (a closed loop near the data, or one
    whose feedback keeps it close to its predictions) narrow the pooled threshold, never the floored one, which
    stays at or above the offline pool's at the same level and still widens with large online scores."""
    rng = np.random.default_rng(5)
    offline = rng.standard_exponential(20)
    kw = dict(alpha=0.05, gamma=0.05 / 0.95, tracking=0.1, widen_only=True)
    pooled = AdaptiveConformal(scores=offline, **kw)
    floored = AdaptiveConformal(scores=offline, offline_floor=True, **kw)
    start = floored.threshold
    assert start == pooled.threshold == conformal_quantile(offline, 0.05)
    for _ in range(60):                                            # small closed-loop scores, all covered
        score = float(0.2 * rng.standard_exponential())
        for aci in (pooled, floored):
            aci.update(score, aci.threshold)
    assert pooled.threshold < 0.7 * start                          # the pooled quantile fell (2.18 -> 1.43)
    assert floored.threshold == start                              # the floor held
    for aci in (pooled, floored):                                  # large scores: both widen, the floor with them
        for _ in range(10):
            aci.update(float(3.0 * start), aci.threshold)
    assert floored.threshold >= pooled.threshold and floored.threshold > start
    assert floored.alpha_t == pooled.alpha_t < 0.05                # the level follows the misses alike
    from rkmpc_bench.controllers.conformal import CalibratedTube
    with pytest.raises(ValueError, match="online_scores"):
        CalibratedTube(online_scores="narrow")


def test_longest_calibration_never_narrows_the_threshold():
    from rkmpc_bench.controllers.conformal import CalibratedTube
    model, task = _toy_model()
    for T, alpha in ((4, 0.2), (6, 0.1), (3, 0.05)):
        fits = {c: CalibratedTube(alpha=alpha, calibration=c).fit(model, task.P, 0.01, T) for c in ("all", "longest")}
        assert fits["longest"].threshold_ >= fits["all"].threshold_
        assert fits["longest"].first_step_threshold_ >= fits["all"].first_step_threshold_
        assert fits["longest"].calibration_length_ >= fits["all"].calibration_length_ >= 1
    with pytest.raises(ValueError, match="conformal_calibration"):
        CalibratedTube(calibration="shortest")


def test_conformal_quantile_edge_cases():
    assert conformal_quantile([1.0, 2.0], 0.05) == np.inf      # rank 3 > n = 2
    assert conformal_quantile([], 0.1) == np.inf
    assert conformal_quantile(np.arange(19.0), 0.05) == 18.0    # rank ceil(20 * 0.95) = 19: the largest


def test_aci_long_run_miscoverage_tracks_alpha_under_a_shift():
    """Gibbs and Candes: |mean err - alpha| <= (max(alpha, 1 - alpha) + gamma) / (gamma n) for any sequence."""
    rng = np.random.default_rng(1)
    alpha, gamma, n = 0.1, 0.02, 4000
    aci = AdaptiveConformal(alpha, gamma, list(rng.standard_exponential(50)))
    misses = 0
    for t in range(n):
        scale = 1.0 if t < n // 2 else 3.0             # the distribution shifts halfway
        score = scale * rng.standard_exponential()
        misses += not aci.update(score, aci.threshold)
    bound = (max(alpha, 1 - alpha) + gamma) / (gamma * n)
    assert abs(misses / n - alpha) <= bound + 0.02          # + the cap's effect (documented deviation)
    assert aci.updates == n



@pytest.mark.parametrize("delay", [0, 5])
def test_aci_beyond_the_largest_score_keeps_the_level_bounded_on_an_adversarial_sequence(delay):
    """Module docstring: with the tracker, misses beyond the largest score are bounded, so alpha_t is too.

    The adversary makes every segment miss for as long as it can (a score just above the threshold it was
    planned with, but at most B: a state creeping away from the data); each segment is resolved ``delay`` updates after it was planned (open segments).
    The level stays above ``-gamma (E* + T + 2)`` and the miscoverage within the docstring's bound; without
    the tracker (the threshold stuck at the largest score) the level falls without limit.
    """
    alpha, B, n, ell = 0.05, 100.0, 3000, 0.1
    gamma = alpha / (1 - alpha)
    rng = np.random.default_rng(3)
    offline = list(rng.uniform(0.5, 1.0, 30))
    for tracking in (ell, 0.0):
        aci = AdaptiveConformal(alpha, gamma, offline, tracking=tracking)
        planned, misses, lowest = [], 0, aci.alpha_t
        for t in range(n):
            planned.append(aci.threshold)
            if len(planned) > delay:
                c = planned.pop(0)
                misses += not aci.update(min(B, 1.001 * c), c)
                lowest = min(lowest, aci.alpha_t)
        updates = aci.updates
        if tracking:
            e_star = (B / max(offline) - 1) / ell
            assert lowest >= -gamma * (e_star + delay + 2)
            assert misses / updates <= alpha + (alpha + gamma * (e_star + delay + 2)) / (gamma * updates)
            assert misses / updates < 2 * alpha           # and in fact near alpha over these updates
        else:
            assert lowest < -gamma * n * 0.5              # stuck at the largest score: a miss at every segment
            assert misses == updates


def test_aci_step_size_auto_moves_the_level_to_the_edge_in_one_miss():
    from rkmpc_bench.controllers.conformal import CalibratedTube
    tube = CalibratedTube(alpha=0.05)
    assert tube.gamma == pytest.approx(0.05 / 0.95)
    aci = AdaptiveConformal(0.05, tube.gamma, list(np.linspace(0.1, 1.0, 40)))
    aci.record(False)
    assert aci.alpha_t == pytest.approx(0.0, abs=1e-15) and aci.capped and aci.threshold == pytest.approx(1.0)
    aci.record(False)                                     # without the tracker a further miss changes nothing
    assert aci.threshold == pytest.approx(1.0)
    aci2 = AdaptiveConformal(0.05, tube.gamma, list(np.linspace(0.1, 1.0, 40)), tracking=0.1)
    aci2.record(False)
    aci2.record(False)
    assert aci2.threshold == pytest.approx(1.0 * (1 + 0.1 * 0.95))
    for _ in range(5):
        aci2.record(True)
    assert aci2.threshold == pytest.approx(1.0 * (1 + 0.1 * (0.95 - 5 * 0.05)))


def test_aci_widen_only_never_narrows_below_the_offline_quantile():
    """alpha_t <= alpha: a long run of covered segments leaves the offline 1 - alpha quantile, not a smaller one."""
    scores = list(np.linspace(0.1, 1.0, 40))
    q0 = conformal_quantile(scores, 0.05)
    both = AdaptiveConformal(0.05, 0.05 / 0.95, scores)
    once = AdaptiveConformal(0.05, 0.05 / 0.95, scores, widen_only=True)
    for aci in (both, once):
        aci.record(False)
        for _ in range(200):
            aci.record(True)
    assert once.alpha_t == pytest.approx(0.05) and once.threshold == q0
    assert both.alpha_t > 0.5 and both.threshold < q0     # ACI as published narrows past the offline level


def _scalar_calibration(T, c, gamma=0.1):
    """A 1-state, 1-row OnlineCalibration whose model is x+ = x + u (A = B = C = P = 1) and sigma_k = k."""
    aci = AdaptiveConformal(0.1, gamma, [c] * 9)          # 9 scores of c: threshold c at alpha 0.1
    one = np.eye(1)
    cal = OnlineCalibration(aci, one, one, T)
    sigma = np.arange(1.0, T + 1)[None, :]
    return aci, cal, dict(A=one, B=one, Ed=np.zeros(1), sigma=sigma, c=c)


def test_online_calibration_reports_a_miss_at_once_and_a_cover_at_completion():
    """A segment's miss reaches ACI at the step its score exceeds its threshold; a cover only after T steps."""
    T, c = 3, 1.0
    aci, cal, seg = _scalar_calibration(T, c)
    cal.open(np.zeros(1), **seg)                         # predicted x_k = 0 (u = 0): residual r_k = x_k
    cal.score(np.array([0.5]), np.zeros(1))              # r_1 = 0.5 <= c sigma_1 = 1: no report yet
    assert aci.updates == 0 and cal.coverage_steps == 1 and cal.coverage_hits == 1
    cal.score(np.array([2.5]), np.zeros(1))              # r_2 / sigma_2 = 1.25 > c: a miss, reported now
    assert (aci.updates, aci.misses) == (1, 1)
    assert aci.scores[-1] == pytest.approx(1.25)         # its partial score entered the pool
    cal.score(np.array([6.0]), np.zeros(1))              # completes: the full score replaces the partial one
    assert (aci.updates, aci.misses) == (1, 1) and aci.scores[-1] == pytest.approx(2.0) and len(aci.scores) == 10
    aci2, cal2, seg2 = _scalar_calibration(T, c)
    cal2.open(np.zeros(1), **seg2)
    for x in (0.5, 1.0, 2.9):                            # ratios 0.5, 0.5, 0.97: covered, reported at step T
        assert aci2.updates == 0
        cal2.score(np.array([x]), np.zeros(1))
    assert (aci2.updates, aci2.misses) == (1, 0) and aci2.scores[-1] == pytest.approx(2.9 / 3)


def test_online_calibration_advances_each_open_segment_under_the_applied_input():
    """Overlapping segments: each is predicted from its own start under the inputs applied after it."""
    T = 2
    aci, cal, seg = _scalar_calibration(T, 10.0, gamma=0.0)
    x, inputs = np.zeros(1), [np.array([1.0]), np.array([-0.5]), np.array([0.25])]
    for u in inputs:                                     # the true system is the model: every residual is zero
        cal.open(x.copy(), **seg)
        x = x + u
        cal.score(x, u)
    # segments opened at steps 0 and 1 have completed, covered, with score 0; the third is open after 1 step
    assert aci.updates == 2 and aci.misses == 0 and aci.scores[-2:] == [0.0, 0.0]
    assert cal.coverage_steps == 3 and cal.coverage_hits == 3
    cal.open(None)                                       # no segment this step (an episode's first step)
    cal.score(x, np.zeros(1))
    assert aci.updates == 3                              # only the third segment completed


def test_segment_score_is_the_least_scale_that_covers():
    sigma = np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0]])
    R = np.array([[0.5, -1.0], [1.0, 0.2], [0.3, 0.9]])      # (K, rows)
    c = segment_score(R, sigma)
    assert c == pytest.approx(0.9)
    assert np.all(R <= c * sigma[:, :3].T + 1e-12)


def test_response_shape_is_cumulative_gain():
    A = np.array([[0.5, 0.0], [0.0, 0.2]])
    E = np.array([[1.0], [0.0]])
    sigma = response_shape(A, E, np.array([[1.0, 0.0]]), 3)
    np.testing.assert_allclose(sigma, [[1.0, 1.5, 1.75]])


def test_rkmpc_online_level_widens_only_by_default(tiny_config, tmp_path):
    """In closed loop the default level never exceeds alpha; ACI as published (aci_narrowing) lets it rise."""
    tiny_config["controllers"] = [{"name": "rkmpc"},
                                  {"name": "rkmpc", "label": "narrowing", "params": {"aci_narrowing": True}}]
    tiny_config["episode_steps"] = 40
    res = run_experiment(parse_experiment(tiny_config), output_dir=tmp_path, progress=False, certify=False)
    ep = res.episodes
    assert (ep["error"].fillna("") == "").all()
    assert np.allclose(ep["aci_gamma"], 0.05 / 0.95)        # aci_gamma: auto
    assert (ep["aci_updates"] > 0).all()
    default, narrowing = ep[ep.controller == "rkmpc"], ep[ep.controller == "narrowing"]
    assert (default["alpha_final"] <= 0.05 + 1e-12).all()
    covered = narrowing[narrowing["aci_miss_rate"] == 0]      # case 2: no segment missed
    assert len(covered) and (covered["alpha_final"] > 0.05).all()


def test_conformal_rkmpc_backoffs_are_the_threshold_times_the_shape(tiny_config, tmp_path):
    tiny_config["controllers"] = [{"name": "rkmpc", "label": "conformal",
                                   "params": {"tube": "conformal", "conformal_shape": "response"}}]
    tiny_config["episode_steps"] = 25
    tiny_config["plan_steps"] = [0]
    res = run_experiment(parse_experiment(tiny_config), output_dir=tmp_path, progress=False, certify=False)
    ep = res.episodes
    assert (ep["error"].fillna("") == "").all()
    assert (ep["calibration_scores"] == 30).all()            # one segment per training transition, 5 folds
    assert np.isfinite(ep["c_hat_offline"]).all()
    steps = res.steps
    acted = steps[steps["wall_time_s"].notna()]
    robust = acted["fallback_kind"].fillna("") == ""
    assert (acted["certified"] == robust).all()               # certified exactly when the robust layer acted
    assert robust.any()
    # plans of the robust layer carry Gamma_{i,k} = c_hat sigma_{i,k}: nondecreasing in k, zero at k = 0
    p = res.plans
    bcols = [c for c in p.columns if c.startswith("backoff_")]
    for _, g in p.groupby("run_id"):
        b = g.sort_values("k")[bcols].to_numpy()
        assert np.all(b[0] == 0) and np.all(np.diff(b[1:], axis=0) >= -1e-12)


def test_bad_conformal_parameters_name_the_field():
    for kw, field in (({"tube": "gauss"}, "tube"), ({"alpha": 1.5}, "alpha"), ({"aci_gamma": -1}, "aci_gamma"),
                      ({"aci_gamma": "fast"}, "aci_gamma"), ({"aci_tracking": -0.1}, "aci_tracking"),
                      ({"aci_narrowing": "yes"}, "aci_narrowing"),
                      ({"untrusted": "maybe"}, "untrusted"), ({"conformal_shape": "wide"}, "conformal_shape"),
                      ({"conformal_floor": 0}, "conformal_floor"), ({"conformal_floor": float("nan")}, "conformal_floor"),
                      ({"conformal_calibration": "short"}, "conformal_calibration")):
        with pytest.raises(ValueError, match=field):
            make_controller("rkmpc", kw)


def test_rkmpc_paper_refuses_the_relative_lifting():
    with pytest.raises(ValueError, match="relative"):
        make_controller("rkmpc-paper", {"relative": ["x_p"]})


def test_untrusted_safe_default_applies_the_input_set_centre(tiny_config, tmp_path):
    # weak actuator, case 2: the robust layer is infeasible early and the one-step tube refuses the model
    tiny_config["env"] = {"id": "rkmpc_bench/Duffing-v0", "kwargs": {"max_force": 2.0}}
    tiny_config["scenarios"] = tiny_config["scenarios"][1:]
    tiny_config["controllers"] = [{"name": "rkmpc", "params": {"untrusted": "safe-default", "history": "repeat"}}]
    tiny_config["seeds"] = [0, 1, 2]
    tiny_config["episode_steps"] = 30
    res = run_experiment(parse_experiment(tiny_config), output_dir=tmp_path, progress=False, certify=False)
    safe = res.steps[res.steps["fallback_kind"] == "safe-default"]
    assert len(safe), "the weak actuator makes the untightened layer's next state unsafe under the tube"
    np.testing.assert_allclose(safe["u"].to_numpy(float), 0.0)   # the centre of the symmetric action box


def test_certified_metrics_attribute_violations_to_the_step_that_chose_the_input():
    steps = pd.DataFrame({"t": [0, 1, 2, 3], "certified": [True, False, True, False],
                          "violation": [-1.0, 0.1, 0.2, -0.5]})
    m = certified_metrics(steps, 1e-6)
    # x_1 (violating) was chosen at t = 0 (certified); x_2 (violating) at t = 1 (uncertified)
    assert m == {"certified_rate": pytest.approx(2 / 3), "violations_certified": 1, "violations_uncertified": 1}


def test_prediction_skill_trusts_the_duffing_model_and_not_the_tumbling_quadrotor_one(tmp_path):
    """The held-out skill test of untrusted='auto': a model worse than persistence never acts."""
    from rkmpc_bench import load_config
    from rkmpc_bench.controllers.conformal import prediction_skill
    from rkmpc_bench.data import collect
    from rkmpc_bench import make_env

    exp = load_config("duffing_paper")
    env = make_env(exp, exp.scenarios[0])
    ds = collect(env, 5, 6, 0, reset_options=exp.scenarios[0].reset_options())
    ctrl = make_controller("rkmpc", {"horizon": 10}).fit(ds)
    assert ctrl.prediction_skill_ < 0.5 and ctrl.model_trusted_
    env.close()

    exp = load_config("quadrotor_waypoint")        # the paper's recipe: random commands tumble the drone
    raw = {"name": "q", "env": {"id": exp.env.id}, "episode_steps": 15, "seeds": [0],
           "data": {"trajectories": exp.data.trajectories, "steps": exp.data.steps,
                    "action_scale": exp.data.action_scale},
           "controller_defaults": {"d_x": 2, "d_u": 2, "horizon": 15},
           "scenarios": [{"name": sc.name, "initial_state": sc.initial_state, "target": sc.target}
                         for sc in exp.scenarios],
           "controllers": [{"name": "rkmpc", "params": {"relative": ["x", "y", "z"]}}]}
    res = run_experiment(parse_experiment(raw), output_dir=tmp_path, progress=False, certify=False)
    ep = res.episodes.iloc[0]
    assert ep["prediction_skill"] > 1 and not ep["model_trusted"]
    acted = res.steps[res.steps["wall_time_s"].notna()]
    assert (acted["fallback_kind"] == "safe-default").all() and (acted["status"] == "untrusted_model").all()
    np.testing.assert_allclose(acted[["m1", "m2", "m3", "m4"]].to_numpy(float), 0.0)   # hover: the box's centre


def test_empirical_shape_follows_the_residual_quantiles_and_extrapolates_with_the_response():
    from rkmpc_bench.controllers.conformal import MIN_SHAPE_SAMPLES, empirical_shape

    rng = np.random.default_rng(3)
    sigma = np.tile(np.arange(1.0, 11.0), (2, 1))             # response shape growing linearly to k = 10
    residuals = [rng.normal(0, 0.1, size=(6, 2)) for _ in range(40)]   # calibrated up to k = 6, flat in k
    shape = empirical_shape(residuals, sigma)
    q = np.quantile(np.abs(np.array([R for R in residuals])), 0.9, axis=0).T   # (rows, 6)
    np.testing.assert_allclose(shape[:, :6], np.maximum.accumulate(q, axis=1))
    np.testing.assert_allclose(shape[:, 6:], shape[:, 5:6] * sigma[:, 6:] / sigma[:, 5:6])
    assert np.all(np.diff(shape, axis=1) >= 0)
    few = [R[:2] for R in residuals[:MIN_SHAPE_SAMPLES - 1]]
    np.testing.assert_array_equal(empirical_shape(few, sigma), sigma)   # too few residuals: the response shape


def test_incremental_weights_and_shape_agree():
    """vec_F(sigma_inc - delta0 sigma) = W s, and a plan that does not move gets delta0 times the response shape."""
    from rkmpc_bench.controllers.conformal import incremental_shape, incremental_weights

    rng = np.random.default_rng(3)
    G, s = rng.random((3, 6)), rng.random(6)
    W = incremental_weights(G)
    assert np.all(W >= 0)
    np.testing.assert_allclose((W @ s).reshape((3, 6), order="F"), incremental_shape(G, s, 0.0), atol=1e-14)
    np.testing.assert_allclose(incremental_shape(G, np.zeros(6), 0.2), 0.2 * np.cumsum(G, axis=1), atol=1e-14)
    np.testing.assert_allclose(incremental_shape(G, s, 0.2),
                               incremental_shape(G, s, 0.0) + 0.2 * np.cumsum(G, axis=1), atol=1e-14)


def test_incremental_bound_holds_for_a_lipschitz_model_error():
    """The derivation of the incremental shape (conformal module), checked on a system it applies to exactly.

    x+ = A x + B u + E eps(x, u) with ||eps(z) - eps(z')||_2 <= L ||(z - z') / scale||_inf, predicted by the
    offset-free predictor with d = eps(z_{t-1}): every residual p_i'(x_{t+k} - xhat_{t+k}) is at most
    L sum_{j<k} G_{i,k-1-j} ||(z_{t+j} - z_{t-1}) / scale||_inf at the true points z_{t+j}.
    """
    from rkmpc_bench.controllers.conformal import incremental_shape, predict_segment, response_gains, scaled_distance

    rng = np.random.default_rng(4)
    A = np.array([[1.0, 0.1], [-0.2, 0.95]])
    B = np.array([[0.0], [0.1]])
    E = np.eye(2)
    C = np.eye(2)
    P = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    scale = np.array([0.5, 1.0, 2.0])
    a = 0.03   # eps = a (sin(z1/scale1), tanh(z3/scale3)): 2-norm Lipschitz <= a sqrt(2) in the scaled inf-norm
    L = a * np.sqrt(2)

    def eps(x, u):
        return a * np.array([np.sin(x[0] / scale[0]), np.tanh(u[0] / scale[2])])

    T = 8
    G = response_gains(A, E, P @ C, T)
    worst = 0.0
    for _ in range(200):
        x_prev, u_prev = rng.normal(size=2), rng.normal(size=1)
        x0 = A @ x_prev + B @ u_prev + eps(x_prev, u_prev)
        U = rng.normal(size=(T, 1))
        X, x = [], x0
        for u in U:
            X.append(np.concatenate([x, u]))
            x = A @ x + B @ u + eps(x, u)
            X[-1] = (X[-1], x)
        pts = np.array([z for z, _ in X])
        x_true = np.array([xn for _, xn in X])
        xhat = predict_segment(A, B, E, C, x0, U, eps(x_prev, u_prev))
        r = (x_true - xhat) @ P.T                                             # (T, rows)
        s = scaled_distance(pts, np.concatenate([x_prev, u_prev]), scale)
        bound = L * incremental_shape(G, s, 0.0)                              # (rows, T)
        assert np.all(r.T <= bound + 1e-12)
        worst = max(worst, float(np.max(r.T / np.maximum(bound, 1e-300))))
    assert worst > 0.2                                                        # the bound is not vacuous


def test_incremental_rkmpc_plans_meet_their_own_tube(tiny_config):
    """Closed loop: the recorded back-offs are c_hat (delta0 sigma + W s) at the plan's distances, the plan keeps
    X + Gamma <= q, and the first step of an episode (no realised residual) is not certified."""
    from rkmpc_bench.controllers.conformal import scaled_distance
    from rkmpc_bench.data import collect
    from rkmpc_bench import make_env

    exp = parse_experiment(tiny_config)
    sc = exp.scenarios[0]
    env = make_env(exp, sc)
    ds = collect(env, 5, 6, 0, reset_options=sc.reset_options())
    ctrl = make_controller("rkmpc", {"tube": "conformal", "conformal_shape": "incremental", "horizon": 10}).fit(ds)
    obs, _ = env.reset(seed=0, options=sc.reset_options())
    task = env.get_wrapper_attr("task")
    ctrl.reset(obs, task)
    robust_steps = 0
    for t in range(30):
        z_prev = None if ctrl.psi_ is None else np.concatenate([ctrl.psi_, ctrl.u_prev_])
        u = ctrl.act(obs)
        st = ctrl.last_stats
        if t == 0:
            assert not st.extra.get("certified", False)
        if st.fallback == "" and st.backoffs is not None and z_prev is not None:
            robust_steps += 1
            assert st.extra["certified"]
            S, U = ctrl._last_S, ctrl.plan_
            tube = ctrl.calibrated_tube_
            s = scaled_distance(np.vstack([S[:, :-1], U]).T, z_prev, tube.scale_)
            n_s = task.P.shape[0]
            expect = ctrl.c_hat_ * (ctrl.conformal_floor * tube.sigma_
                                    + (tube.W_inc_ @ s).reshape((n_s, ctrl.horizon), order="F"))
            np.testing.assert_allclose(st.backoffs[1:].T, expect, rtol=1e-9, atol=1e-12)
            X = task.P @ st.planned_states[1:].T
            assert np.all(X + st.backoffs[1:].T <= task.q[:, None] + 1e-6)
        obs, _, term, trunc, _ = env.step(u)
        if term or trunc:
            break
    env.close()
    assert robust_steps >= 10


def _toy_model():
    from rkmpc_bench.koopman import KoopmanModel
    from _helpers_toy import toy_dataset
    ds = toy_dataset(np.random.default_rng(7), n_traj=5, steps=8)
    return KoopmanModel(d_x=1, d_u=1, ridge=0.01).fit(ds), ds.task


def test_calibrated_tube_values_follow_the_shape_and_threshold():
    """The part's back-off values: Gamma = c_hat sigma (response); c_hat (delta0 sigma + W_inc s) (incremental),
    with the response threshold and W = 0 at an episode's first step; an infinite threshold is capped finite."""
    from rkmpc_bench.controllers.conformal import CalibratedTube, incremental_weights, response_gains
    model, task = _toy_model()
    T = 4
    rows = task.P @ model.C_
    G = response_gains(model.A_, model.E_, rows, T)
    for shape in ("response", "incremental"):
        tube = CalibratedTube(alpha=0.2, aci_gamma=0.0, shape=shape, floor=0.1).fit(model, task.P, 0.01, T)
        assert np.isfinite(tube.threshold_) and tube.threshold_ == conformal_quantile(tube.scores_, 0.2)
        tube.reset(task.P, model.C_)
        tube.refresh(model.A_, model.E_, rows)
        np.testing.assert_allclose(tube.sigma_, np.cumsum(G, axis=1))
        c = tube.aci_.threshold
        gamma, W = tube.backoff(incremental_now=shape == "incremental")
        if shape == "response":
            assert W is None
            np.testing.assert_allclose(gamma, c * tube.sigma_)
        else:
            np.testing.assert_allclose(gamma, c * 0.1 * tube.sigma_)
            np.testing.assert_allclose(W, c * incremental_weights(G))
            gamma0, W0 = tube.backoff(incremental_now=False)         # first step: the response threshold
            np.testing.assert_allclose(gamma0, tube.first_step_threshold_ * tube.sigma_)
            assert not W0.any()
        assert tube.c_hat_ == c
        tube.scores_ = np.array([])                                    # no scores: ACI's threshold is infinite
        tube.reset(task.P, model.C_)
        gamma_inf, W_inf = tube.backoff(incremental_now=shape == "incremental")
        assert np.isinf(tube.c_hat_) and np.all(gamma_inf == 1e12)   # capped finite: the robust layer is infeasible
        assert W_inf is None or not W_inf.any()
    with pytest.raises(ValueError, match="conformal_shape"):
        CalibratedTube(shape="gaussian")


def test_safe_default_is_the_data_collection_policy_when_there_is_one():
    """Item 8's declared safe input: the controller the data were collected around ('safe-policy'), else the centre."""
    from rkmpc_bench import load_config, make_env
    from rkmpc_bench.controllers.base import Controller, StepStats
    from rkmpc_bench.data import ControllerExploration, collect

    class Brake(Controller):
        """u = clip(-0.5 y_p): the policy the data were collected around."""

        def fit(self, dataset):
            return self

        def reset(self, obs, task):
            self.resets = getattr(self, "resets", 0) + 1

        def act(self, obs):
            self.last_stats = StepStats()
            return np.clip(np.array([-0.5 * obs[1]]), -1.0, 1.0)

    exp = load_config("duffing_paper")
    sc = exp.scenarios[1]
    env = make_env(exp, sc)
    brake = Brake()
    explore = ControllerExploration(brake, 0.5, env.action_space.low, env.action_space.high)
    ds = collect(env, 5, 6, 0, policy=explore, reset_options=sc.reset_options())
    assert ds.policy is brake and ds.extended([]).policy is brake
    assert collect(env, 1, 3, 0, reset_options=sc.reset_options()).policy is None   # random inputs: no policy
    for safe_default, kind in (("auto", "safe-policy"), ("centre", "safe-default")):
        ctrl = make_controller("rkmpc", {"safe_default": safe_default}, exp.controllers[0].defaults).fit(ds)
        ctrl.model_trusted_ = False            # as if the skill test had failed: no layer of the model acts
        obs, _ = env.reset(options=sc.reset_options())
        ctrl.reset(obs, env.unwrapped.task)
        for _ in range(5):
            u = ctrl.act(obs)
            assert ctrl.last_stats.fallback == kind and not ctrl.last_stats.extra["certified"]
            expected = np.clip([-0.5 * obs[1]], -1.0, 1.0) if kind == "safe-policy" else np.zeros(1)
            np.testing.assert_allclose(u, expected)
            obs, *_ = env.step(u.astype(np.float32))
        if kind == "safe-policy":          # a copy of the policy acts (reset per episode), not the collector's object
            assert ctrl.safe_policy_ is not brake and ctrl.safe_policy_.resets == brake.resets + 1
    env.close()
    with pytest.raises(ValueError, match="safe_default"):
        make_controller("rkmpc", {"safe_default": "hover"})
