"""The layer problems' part (controllers/layers.py): the tube-prefix search and the emitted data."""
import math

import numpy as np
from hypothesis import given, settings, strategies as st

from rkmpc_bench.controllers.layers import largest_feasible


def _probe_upto(k_star):
    calls = []

    def probe(K):
        calls.append(K)
        return K <= k_star

    return probe, calls


@settings(max_examples=300, deadline=None)
@given(T=st.integers(2, 40), data=st.data())
def test_largest_feasible_finds_the_boundary_from_any_start(T, data):
    """For a monotone probe, every start finds the same largest feasible K as an exhaustive scan, each K probed once."""
    k_star = data.draw(st.integers(0, T - 1), label="k_star")       # 0: no K >= 1 is feasible
    start = data.draw(st.one_of(st.none(), st.integers(-3, T + 3)), label="start")
    probe, calls = _probe_upto(k_star)
    assert largest_feasible(probe, 0, T, start=start) == k_star
    assert len(calls) == len(set(calls))                              # never the same K twice
    assert all(0 < K < T for K in calls)
    bisect = math.ceil(math.log2(T))
    assert len(calls) <= (bisect if start is None else 2 * bisect + 2)


def test_largest_feasible_takes_two_probes_when_k_stays_or_grows_by_one():
    """The warm start of consecutive prefix steps: K* = start or start - 1 costs two solves (bisection: four at T = 10)."""
    for k_star in range(1, 9):
        for start in (k_star, k_star + 1):
            probe, calls = _probe_upto(k_star)
            assert largest_feasible(probe, 0, 10, start=start) == k_star
            assert len(calls) == 2, (k_star, start, calls)
    probe, calls = _probe_upto(4)
    assert largest_feasible(probe, 0, 10) == 4 and len(calls) == 4   # bisection: ceil(log2 10) probes


def test_largest_feasible_with_an_empty_bracket_probes_nothing():
    probe, calls = _probe_upto(5)
    assert largest_feasible(probe, 3, 4, start=7) == 3 and calls == []


def test_pair_certificate_is_the_sum_of_the_two_sides_against_the_width():
    """Infeasible exactly where base + s0 slope exceeds the box's width (beyond the 1e-9 margins); None parts are absent."""
    from rkmpc_bench.controllers.layers import pair_certificate

    widths = np.array([1.0, 2.0])
    base = np.array([[0.2, 0.5], [0.9, 1.5]])          # (T = 2, pairs = 2)
    slope = np.array([[0.1, 0.1], [0.2, 0.3]])
    np.testing.assert_array_equal(pair_certificate(widths, base), [[False, False], [False, False]])
    np.testing.assert_array_equal(pair_certificate(widths, base, slope, 1.0), [[False, False], [True, False]])
    np.testing.assert_array_equal(pair_certificate(widths, base, slope, 2.0), [[False, False], [True, True]])
    np.testing.assert_array_equal(pair_certificate(widths, None, slope, 5.0), [[False, False], [False, False]])
    np.testing.assert_array_equal(pair_certificate(widths, None, slope, 5.0 + 1e-6), [[False, False], [True, False]])
    # a sum equal to the width is feasible (the plan may touch both tightened sides)
    assert not pair_certificate(np.array([1.0]), np.array([[1.0]])).any()


def _numbers(rng, N, m, T, n_s, incremental=True):
    from rkmpc_bench.controllers.layers import LayerNumbers

    A = rng.uniform(-0.3, 0.3, (N, N)) + 0.8 * np.eye(N)
    B = rng.normal(size=(N, m))
    from rkmpc_bench.koopman import prediction_matrix

    pred = prediction_matrix(A, B, T)
    Hc = np.eye(m * T) + 0.1 * np.ones((m * T, m * T))
    return LayerNumbers(pred=pred, free=rng.normal(size=N * (T + 1)), hessian=Hc, gradient=rng.normal(size=m * T),
                        cost0=1.0, gamma=rng.uniform(0, 0.1, (n_s, T)), W=rng.uniform(0, 0.1, (n_s * T, T)),
                        gamma_pre=rng.uniform(0, 0.1, (n_s, T)), W_pre=rng.uniform(0, 0.1, (n_s * T, T)),
                        z_prev=rng.normal(size=N + m) if incremental else None, scale=rng.uniform(0.5, 2.0, N + m))


def _same_data(a, b):
    (da, la), (db, lb) = a, b
    assert la == lb
    for name in ("H", "f", "A", "l", "u", "lb", "c0"):
        np.testing.assert_array_equal(getattr(da, name), getattr(db, name))


def test_tube_layers_reuse_the_matrix_only_for_the_same_numbers():
    """A kept matrix serves the same model and weights; new arrays, or other flags, make it again, as a fresh part would."""
    from dataclasses import replace

    from rkmpc_bench.controllers.layers import TubeLayers
    from _helpers_toy import toy_task

    rng = np.random.default_rng(3)
    task = toy_task()
    N, m, T, n_s = 2, 1, 5, task.P.shape[0]
    C = np.eye(N)

    def fresh():
        return TubeLayers(task, C, m, T, "conformal", tube_penalty=1e4, slack_penalty=1e4)

    kept = fresh()
    nums = _numbers(rng, N, m, T, n_s)
    kept.prepare("", nums)
    for layer in ("", "tube-prefix", "soft-tube", "elastic-tube", "nominal", "soft"):
        _same_data(kept.data(layer, nums), fresh().data(layer, nums))
    # a new step: new free response and gradient with the same model -> the kept matrix, new right side
    step = replace(nums, free=rng.normal(size=nums.free.shape), gradient=rng.normal(size=nums.gradient.shape),
                   gamma=rng.uniform(0, 0.1, nums.gamma.shape), z_prev=rng.normal(size=nums.z_prev.shape))
    assert kept.data("", step)[0].A is kept.data("", nums)[0].A
    _same_data(kept.data("", step), fresh().data("", step))
    # a refit (new prediction matrix), new weights, or no previous point (other flags): made again
    refit = replace(step, pred=_numbers(rng, N, m, T, n_s).pred)
    weights = replace(step, W=step.W * 2.0)
    first = replace(step, z_prev=None)
    for other in (refit, weights, first):
        _same_data(kept.data("", other), fresh().data("", other))
        for layer in ("tube-prefix", "nominal", "soft-tube", "elastic-tube", "soft"):   # some from the robust matrix
            _same_data(kept.data(layer, other), fresh().data(layer, other))
    prefix = replace(refit, W_pre=refit.W_pre * 0.5)                   # a new prefix K: new weights, same model
    kept.data("", prefix)
    _same_data(kept.data("tube-prefix", prefix), fresh().data("tube-prefix", prefix))
    assert kept.data("", first)[1] != kept.data("", step)[1]          # no distance variables without z_prev
