"""The online update part (rkmpc_bench.online.OnlineData): pool, exact refit, ridge rule, reset."""
from __future__ import annotations

import numpy as np
import pytest

from rkmpc_bench.koopman import KoopmanModel, amplifies
from rkmpc_bench.online import OnlineData

from _helpers_toy import toy_dataset, toy_trajectory


_dataset = toy_dataset
_online_trajectory = toy_trajectory


def _feed(online, model, traj):
    """Add every transition of ``traj`` (lifted as the controller lifts it) to ``online``."""
    lift = model.lifting_
    psi = lift.initial(traj.states[0])
    for k, u in enumerate(traj.actions):
        x_next = traj.states[k + 1]
        z = np.concatenate([psi, u])
        online.add(z, x_next, online.error(psi, u, x_next))
        psi = lift.update(psi, u, x_next)


@pytest.mark.parametrize("ridge", [0.0, 0.01])
def test_refit_is_the_batch_fit_on_offline_and_online_data(ridge):
    rng = np.random.default_rng(3)
    ds = _dataset(rng)
    model = KoopmanModel(d_x=2, d_u=2, ridge=ridge).fit(ds)
    online = OnlineData("refit", "fixed").fit(model, ridge)
    closed = _online_trajectory(rng, 40)   # more points than the pool's first buffer holds
    _feed(online, model, closed)
    batch = KoopmanModel(d_x=2, d_u=2, ridge=ridge).fit(ds.extended([closed]))
    np.testing.assert_allclose(online.A_data_, batch.A_data_, atol=1e-8)
    np.testing.assert_allclose(online.B_data_, batch.B_data_, atol=1e-8)
    assert online.points_ == 40 and online.Z_.shape[0] == model.psi_train_.shape[0] + 40
    # every pool error is the refitted model's, and the squared norms follow the regressors
    N = model.psi_train_.shape[1]
    E = online.X_ - online.Z_[:, :N] @ online.A_data_.T - online.Z_[:, N:] @ online.B_data_.T
    np.testing.assert_allclose(online.E_, E, atol=1e-12)
    np.testing.assert_allclose(online.Z_sqnorm_, np.sum(online.Z_ ** 2, axis=1), rtol=1e-12)


def test_errors_mode_grows_the_pool_and_keeps_the_model():
    rng = np.random.default_rng(4)
    ds = _dataset(rng)
    model = KoopmanModel(d_x=1, d_u=1, ridge=0.01).fit(ds)
    online = OnlineData("errors").fit(model, 0.01)
    closed = _online_trajectory(rng, 25)
    _feed(online, model, closed)
    np.testing.assert_array_equal(online.A_data_, model.A_data_)
    n0 = model.psi_train_.shape[0]
    np.testing.assert_array_equal(online.E_[:n0], model.errors_train_)
    N = model.psi_train_.shape[1]
    E = online.X_[n0:] - online.Z_[n0:, :N] @ model.A_data_.T - online.Z_[n0:, N:] @ model.B_data_.T
    np.testing.assert_allclose(online.E_[n0:], E, atol=1e-12)


def test_none_mode_records_nothing_and_reset_restores_the_offline_fit():
    rng = np.random.default_rng(5)
    ds = _dataset(rng)
    model = KoopmanModel(d_x=1, d_u=1, ridge=0.01).fit(ds)
    none = OnlineData("none").fit(model, 0.01)
    _feed(none, model, _online_trajectory(rng, 5))
    assert none.points_ == 0 and none.Z_.shape[0] == model.psi_train_.shape[0]
    refit = OnlineData("refit").fit(model, 0.01)
    _feed(refit, model, _online_trajectory(rng, 5))
    assert refit.points_ == 5
    refit.reset()
    assert refit.points_ == 0 and refit.ridge_ == 0.01
    np.testing.assert_array_equal(refit.A_data_, model.A_data_)
    np.testing.assert_array_equal(refit.E_, model.errors_train_)


def test_adaptive_ridge_only_grows_and_ends_on_a_model_that_does_not_amplify():
    rng = np.random.default_rng(6)
    ds = _dataset(rng)
    model = KoopmanModel(d_x=3, d_u=3, ridge=0.0).fit(ds)
    online = OnlineData("refit", "adaptive").fit(model, 0.0)
    ridges = []
    lift = model.lifting_
    x = np.array([0.2, 0.0])
    psi = lift.initial(x)
    for _ in range(30):        # near a steady state: nearly collinear data, the case the rule is for
        u = np.array([0.0])
        x_next = np.array([x[0] + 0.1 * x[1], x[1] - 0.1 * np.sin(x[0])]) * 0.999
        online.add(np.concatenate([psi, u]), x_next, online.error(psi, u, x_next))
        ridges.append(online.ridge_)
        psi, x = lift.update(psi, u, x_next), x_next
    assert all(b >= a for a, b in zip(ridges, ridges[1:]))
    A = lift.assemble(online.A_data_, online.B_data_)[0]
    assert not amplifies(A) or online.ridge_ == 1.0   # the last grid value is taken if none qualifies


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="online"):
        OnlineData("sometimes")
    with pytest.raises(ValueError, match="online_ridge"):
        OnlineData("refit", "shrinking")


def test_lipschitz_tube_part_grows_L_with_the_pool_and_counts_coverage():
    """controllers.tube.LipschitzTube: L from (9), raised (never lowered) by online pairs, coverage of the recorded plan."""
    from rkmpc_bench.controllers.tube import LipschitzTube
    from rkmpc_bench.lipschitz import lipschitz_lower_bound
    rng = np.random.default_rng(8)
    ds = _dataset(rng)
    model = KoopmanModel(d_x=1, d_u=1, ridge=0.01).fit(ds)
    Z0 = np.hstack([model.psi_train_, model.u_train_])
    for online_L in (True, False):
        online = OnlineData("errors").fit(model, 0.01)
        tube = LipschitzTube("scaled", 2.0, online=online_L).fit(model, ds, 0.01, 1, 1, "repeat")
        assert tube.L_offline_ == pytest.approx(2.0 * lipschitz_lower_bound(Z0, model.errors_train_))
        tube.reset(online)
        L0, lift = tube.L_, model.lifting_
        traj = _online_trajectory(rng, 15)
        psi = lift.initial(traj.states[0])
        for k, u in enumerate(traj.actions):
            x_next = traj.states[k + 1]
            z = np.concatenate([psi, u])
            err = online.error(psi, u, x_next)
            online.add(z, x_next, err)
            before = tube.L_
            changed = tube.observe(z, err, online, refitted=False)
            assert tube.L_ >= before and changed == (tube.L_ != before)
            psi = lift.update(psi, u, x_next)
        expected = 2.0 * lipschitz_lower_bound(online.Z_, online.E_)
        if online_L:    # every new pair was seen when its second point arrived: L is (scaled) (9) over the pool
            assert tube.L_ == pytest.approx(max(L0, expected), rel=1e-9)
        else:
            assert tube.L_ == L0
    # coverage: a recorded plan whose realised error lies within L ||z - z_tr|| counts as a hit, and forget_plan drops it
    tube.reset(online)
    z, z_tr = np.zeros(Z0.shape[1]), np.ones(Z0.shape[1])
    tube.record_plan(z, np.zeros(2), z_tr)
    tube.observe(z, np.full(2, 1e-6), OnlineData("none").fit(model, 0.01), refitted=False)
    tube.record_plan(z, np.zeros(2), z)                                   # zero distance: any error misses
    tube.observe(z, np.full(2, 1e-3), OnlineData("none").fit(model, 0.01), refitted=False)
    tube.forget_plan()
    tube.observe(z, np.zeros(2), OnlineData("none").fit(model, 0.01), refitted=False)
    assert (tube.coverage_hits, tube.coverage_steps) == (1, 2)
    with pytest.raises(ValueError, match="lipschitz"):
        LipschitzTube("upper")
