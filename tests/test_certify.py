"""Scenario certificates (rkmpc_bench.certify): nothing beats v*, the inputs reproduce it in the env.

Which scenarios, at which length (the test budget is 60 s on two shared cores):

* FULL, at the shipped episode length (80 steps): the five hand-made scenarios
  of duffing_stress and both of vanderpol. All checks: (a) random shooting,
  (b) SLSQP single shooting, (c) replay through ``env.step``, stage 2.
* SHORT, at ``SHORT_STEPS = 30`` steps: the five seeded random pairs of
  duffing_stress and both duffing_paper cases. Checks (a), (c) and stage 2;
  not (b) (about 2 s per scenario and start).

Tolerances: a search "beats" the certificate when it finds a worst violation
below ``v* - SEARCH_TOL`` with ``SEARCH_TOL = 1e-6`` (IPOPT's acceptable
level; the stage-1 NLP is solved to 1e-9, and the batched rollout of (a)
differs from ``TrueModel.rollout`` by round-off). Replay (c) must match v*
to 1e-9 (it is in fact bit for bit).
"""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import minimize

import rkmpc_bench  # noqa: F401
from rkmpc_bench.certify import (SCENARIO_COLUMNS, STAGE2_TOL, Certificate, certify_experiment, certify_scenario,
                                 read_certificates, worst_violation, write_scenarios)
from rkmpc_bench.cli import main
from rkmpc_bench import load_config
from rkmpc_bench.metrics import tracking_cost
from rkmpc_bench import make_env
from rkmpc_bench.true_model import true_model_of

SEARCH_TOL = 1e-6
SHORT_STEPS = 30

STRESS = load_config("duffing_stress")
PAPER = load_config("duffing_paper")
VDP = load_config("vanderpol")
HAND_MADE = [s.name for s in STRESS.scenarios if not s.name.startswith("random")]
RANDOM = [s.name for s in STRESS.scenarios if s.name.startswith("random")]

#: (experiment as certified, scenario names) per group; keys are "<config>/<scenario>".
GROUPS = {
    "full_stress": (STRESS, HAND_MADE),
    "full_vdp": (VDP, [s.name for s in VDP.scenarios]),
    "short_stress": (replace(STRESS, episode_steps=SHORT_STEPS), RANDOM),
    "short_paper": (replace(PAPER, episode_steps=SHORT_STEPS), [s.name for s in PAPER.scenarios]),
}
FULL = [f"{e.name}/{n}" for g in ("full_stress", "full_vdp") for e, names in [GROUPS[g]] for n in names]
ALL = [f"{e.name}/{n}" for e, names in GROUPS.values() for n in names]


@pytest.fixture(scope="module")
def certified(tmp_path_factory):
    """``"<config>/<scenario>" -> (experiment, scenario, row)``, all certified once (cache in a temp folder)."""
    cache = tmp_path_factory.mktemp("certificates")
    out = {}
    for exp, names in GROUPS.values():
        df = certify_experiment(exp, cache_dir=cache, scenarios=names)
        assert list(df["scenario"]) == names and not df["cached"].any()
        for _, row in df.iterrows():
            sc = next(s for s in exp.scenarios if s.name == row["scenario"])
            out[f"{exp.name}/{sc.name}"] = (exp, sc, row)
    return out


def _setup(exp, sc):
    env = make_env(exp, sc)
    obs, info = env.reset(seed=0, options=sc.reset_options())
    return env, true_model_of(env), env.get_wrapper_attr("task"), np.asarray(info["state"], dtype=float)


def _batched_rollout(model, x0, U):
    """States ``(B, T + 1, n)`` of ``B`` input sequences ``U`` ``(B, T, m)`` by the numpy true model.

    The planar envs' ``model.substep`` broadcasts over a trailing batch axis
    (state ``(n, B)``, action ``(m, B)``); ``test_batched_rollout_is_the_model``
    checks this against :meth:`TrueModel.rollout`.
    """
    B, T, _ = U.shape
    Uc = np.clip(U, model.action_low, model.action_high)
    x = np.repeat(np.asarray(x0, dtype=float)[:, None], B, axis=1)
    out = np.empty((B, T + 1, model.n))
    out[:, 0] = x.T
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(T):
            p = model.stage_parameters(k)
            u = Uc[:, k, :].T
            for _ in range(model.substeps):
                x = model.substep(x, u, p)
            out[:, k + 1] = x.T
    return out


def _batched_worst(task, X):
    V = (X[:, 1:] @ task.P.T - task.q).max(axis=(1, 2))
    return np.where(np.all(np.isfinite(X), axis=(1, 2)), V, np.inf)


def test_batched_rollout_is_the_model():
    env, model, task, x0 = _setup(STRESS, STRESS.scenarios[1])
    U = np.random.default_rng(3).uniform(-1.2, 1.2, size=(3, 20, 1))
    X = _batched_rollout(model, x0, U)
    for b in range(3):
        np.testing.assert_allclose(X[b], model.rollout(x0, U[b]), rtol=0, atol=1e-12)
    env.close()


@pytest.mark.parametrize("key", ALL)
def test_random_shooting_never_beats_v_star(certified, key):
    """(a) 721 input sequences: i.i.d. uniform, bang-bang, constant, and perturbations of the certificate."""
    exp, sc, row = certified[key]
    cert = row["certificate"]
    env, model, task, x0 = _setup(exp, sc)
    T, m = exp.episode_steps, model.m
    rng = np.random.default_rng(11)
    lo, hi = model.action_low, model.action_high
    uniform = rng.uniform(lo, hi, size=(200, T, m))
    switches = rng.random((200, T, m)) < 0.15
    bang = np.where(np.cumsum(switches, axis=1) % 2 == 0, lo, hi)
    bang = np.where(rng.random((200, 1, m)) < 0.5, bang, lo + hi - bang)
    const = np.linspace(lo, hi, 21)[:, None, :].repeat(T, axis=1)
    U_star = cert.inputs_violation
    local = np.concatenate([U_star + s * rng.standard_normal((100, T, m)) for s in (0.01, 0.1, 0.3)])
    worst = np.inf
    for batch in (uniform, bang, const, local):
        worst = min(worst, float(_batched_worst(task, _batched_rollout(model, x0, batch)).min()))
    assert worst >= cert.min_violation - SEARCH_TOL, (key, worst, cert.min_violation)
    env.close()


def _slsqp_worst(model, task, x0, T, U0, maxiter):
    """Single shooting on the numpy model: ``min s`` s.t. ``P x_t - q <= s``, forward-difference gradients."""
    P, q = task.P, task.q
    lo, hi = float(model.action_low[0]), float(model.action_high[0])
    memo = {}

    def evaluate(z):
        key = z.tobytes()
        if key not in memo:
            memo.clear()
            h = 1e-7
            base = np.clip(z[:T], lo, hi)
            steps = np.where(base + h <= hi, h, -h)                           # stay inside the box
            Z = np.repeat(base[None], T + 1, axis=0)
            Z[1:] += np.diag(steps)
            V = _batched_rollout(model, x0, Z[:, :, None])[:, 1:] @ P.T - q     # (T + 1, T, rows)
            c0 = V[0].ravel()
            memo[key] = (c0, ((V[1:].reshape(T, -1) - c0) / steps[:, None]).T)
        return memo[key]

    cons = {"type": "ineq", "fun": lambda z: z[T] - evaluate(z)[0],
            "jac": lambda z: np.hstack([-evaluate(z)[1], np.ones((evaluate(z)[1].shape[0], 1))])}
    z0 = np.r_[U0, evaluate(np.r_[U0, 0.0])[0].max()]
    res = minimize(lambda z: z[T], z0, jac=lambda z: np.r_[np.zeros(T), 1.0], method="SLSQP", constraints=[cons],
                   bounds=[(lo, hi)] * T + [(None, None)], options={"maxiter": maxiter, "ftol": 1e-10})
    return worst_violation(P, q, model.rollout(x0, res.x[:T, None]))     # judged by the exact rollout


@pytest.mark.parametrize("key", FULL)
def test_slsqp_never_beats_v_star(certified, key):
    """(b) SLSQP from zero input (at most 20 iterations) and from the certificate itself (a local optimality check)."""
    exp, sc, row = certified[key]
    cert = row["certificate"]
    env, model, task, x0 = _setup(exp, sc)
    T = exp.episode_steps
    for U0 in (np.zeros(T), cert.inputs_violation[:, 0]):
        found = _slsqp_worst(model, task, x0, T, U0, maxiter=20)
        assert found >= cert.min_violation - SEARCH_TOL, (key, found, cert.min_violation)
    env.close()


@pytest.mark.parametrize("key", ALL)
def test_inputs_reproduce_certificate_in_the_env(certified, key):
    """(c) The stage-1 inputs through ``env.step`` give v* (to 1e-9); stage 2 gives its cost and respects the bound."""
    exp, sc, row = certified[key]
    cert = row["certificate"]
    assert row["min_violation"] == cert.min_violation and cert.steps == exp.episode_steps
    for U, expect in ((cert.inputs_violation, cert.min_violation), (cert.inputs, cert.oracle_violation)):
        env = make_env(exp, sc)
        obs, info = env.reset(seed=0, options=sc.reset_options())
        task = env.get_wrapper_attr("task")
        xs, viol = [info["state"]], []
        for u in U:
            obs, _, terminated, truncated, info = env.step(u)
            xs.append(info["state"])
            viol.append(info["constraint_violation"])
            assert not terminated and not truncated
        assert abs(max(viol) - expect) <= 1e-9, (key, max(viol), expect)
        env.close()
    assert abs(tracking_cost(np.array(xs), cert.inputs, task.target, *exp.cost.matrices(task))
               - cert.oracle_cost) <= 1e-9
    assert cert.oracle_final_error == pytest.approx(np.linalg.norm(xs[-1] - task.target), abs=1e-12)


@pytest.mark.parametrize("key", ALL)
def test_stage2_respects_the_violation_bound(certified, key):
    exp, sc, row = certified[key]
    cert = row["certificate"]
    assert cert.violation_bound == max(cert.min_violation, 0.0) + STAGE2_TOL
    assert cert.oracle_violation <= cert.violation_bound
    if cert.min_violation <= -STAGE2_TOL:
        assert cert.oracle_violation <= 1e-7      # a safe scenario gets a safe oracle path
    env, model, task, x0 = _setup(exp, sc)
    Q, R = exp.cost.matrices(task)
    J1 = tracking_cost(model.rollout(x0, cert.inputs_violation), cert.inputs_violation, task.target, Q, R)
    assert cert.oracle_cost <= J1
    assert cert.status_violation.startswith("Solve_Succeeded") and cert.status_cost == "Solve_Succeeded"
    assert row["starts"] == 8 and row["best_start"] in [s.name for s in cert.start_results]
    assert row["safe_feasible"] == (cert.min_violation <= 0) and row["unavoidable"] == (cert.min_violation > 0)
    assert row["margin"] == -cert.min_violation and row["model_exact"] and row["model_unmodelled"] == ""
    env.close()


def test_plunge_is_unavoidable_and_weak_actuator_has_room(certified):
    plunge = certified["duffing_stress/plunge"][2]
    weak = certified["duffing_stress/weak_actuator"][2]
    assert plunge["unavoidable"] and not plunge["safe_feasible"]
    assert 0.45 < plunge["min_violation"] < 0.53          # an earlier SLSQP search found about +0.49
    assert weak["safe_feasible"] and weak["margin"] > 0.75  # earlier search: about 0.8
    # every shipped scenario but plunge has a safe path (the figures of the report)
    for key, (_, _, row) in certified.items():
        assert row["safe_feasible"] == (key != "duffing_stress/plunge"), key


def test_cache_hit_and_miss(tmp_path):
    exp = replace(PAPER, episode_steps=8)
    first = certify_experiment(exp, cache_dir=tmp_path, scenarios=["case1"])
    files = sorted(tmp_path.glob("*.json"))
    assert not first["cached"].any() and len(files) == 1 and files[0].stem == first["cache_key"].iloc[0]
    again = certify_experiment(exp, cache_dir=tmp_path, scenarios=["case1"])
    assert again["cached"].all()
    a, b = first["certificate"].iloc[0], again["certificate"].iloc[0]
    np.testing.assert_array_equal(a.inputs_violation, b.inputs_violation)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.min_violation == b.min_violation and a.oracle_cost == b.oracle_cost
    # anything that changes the answer changes the key: the weights, the length, the env kwargs
    for other in (replace(exp, cost=replace(exp.cost, R=0.1)), replace(exp, episode_steps=9),
                  replace(exp, env=replace(exp.env, kwargs={"max_force": 4.0}))):
        df = certify_experiment(other, cache_dir=tmp_path, scenarios=["case1"])
        assert not df["cached"].any() and df["cache_key"].iloc[0] != first["cache_key"].iloc[0]
    assert len(list(tmp_path.glob("*.json"))) == 4
    # cache=False neither reads nor writes; a corrupt file is a miss and is rewritten
    off = certify_experiment(exp, cache_dir=tmp_path / "off", scenarios=["case1"], cache=False)
    assert not off["cached"].any() and not (tmp_path / "off").exists()
    files[0].write_text("{not json")
    redo = certify_experiment(exp, cache_dir=tmp_path, scenarios=["case1"])
    assert not redo["cached"].any() and json.loads(files[0].read_text())["min_violation"] == a.min_violation


def test_default_cache_folder_from_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("RKMPC_BENCH_CACHE", str(tmp_path / "here"))
    certify_experiment(replace(PAPER, episode_steps=4), scenarios="case2")
    assert len(list((tmp_path / "here").glob("*.json"))) == 1


def test_write_scenarios_and_read_back(tmp_path):
    df = certify_experiment(replace(VDP, episode_steps=6), cache=False)
    path = write_scenarios(df, tmp_path / "out")
    table = pd.read_csv(path)
    assert list(table.columns) == list(SCENARIO_COLUMNS) and list(table["scenario"]) == ["regulate", "setpoint"]
    certs = read_certificates(tmp_path / "out")
    for _, row in df.iterrows():
        np.testing.assert_array_equal(certs[row["scenario"]].inputs_violation, row["certificate"].inputs_violation)
        np.testing.assert_array_equal(certs[row["scenario"]].inputs, row["certificate"].inputs)
    assert not list((tmp_path / "out").glob(".*.tmp"))          # atomic writes leave no temporary file


def test_env_without_true_model_gives_a_row_not_a_crash(tmp_path):
    exp = replace(load_config("pendulum_wrapped"), episode_steps=5)
    df = certify_experiment(exp, cache_dir=tmp_path)
    assert list(df["status_violation"]) == ["no true model"] * len(exp.scenarios)
    assert df["min_violation"].isna().all() and df["oracle_cost"].isna().all() and df["certificate"].isna().all()
    write_scenarios(df, tmp_path / "out")                        # and it can be written


def test_shooting_at_control_steps_agrees():
    exp = replace(STRESS, episode_steps=15)
    sc = next(s for s in exp.scenarios if s.name == "plunge")
    env, model, task, x0 = _setup(exp, sc)
    Q, R = exp.cost.matrices(task)
    kw = dict(n_random=0, n_bangbang=1)
    sub = certify_scenario(model, task, x0, 15, Q, R, shooting="substeps", **kw)
    step = certify_scenario(model, task, x0, 15, Q, R, shooting="steps", **kw)
    assert step.shooting == "steps" and step.starts == 5       # zero, low, high, bangbang0, single_shooting
    assert [s.name for s in step.start_results] == ["zero", "low", "high", "bangbang0", "single_shooting"]
    assert abs(step.min_violation - sub.min_violation) <= SEARCH_TOL
    assert abs(step.oracle_cost - sub.oracle_cost) <= 1e-4 * sub.oracle_cost
    env.close()


def test_start_kinds_can_be_chosen():
    env, model, task, x0 = _setup(STRESS, STRESS.scenarios[0])
    cert = certify_scenario(model, task, x0, 6, np.eye(2), 0.01 * np.eye(1), starts=("high", "random"), n_random=1)
    assert [s.name for s in cert.start_results] == ["high", "random0"] and cert.best_start in ("high", "random0")
    env.close()


def test_certificate_round_trips_through_plain_data():
    exp = replace(VDP, episode_steps=5)
    cert = certify_experiment(exp, cache=False, scenarios=["setpoint"])["certificate"].iloc[0]
    back = Certificate.from_dict(json.loads(json.dumps(cert.to_dict())))
    assert back.row() == cert.row() and back.start_results == cert.start_results
    np.testing.assert_array_equal(back.states_violation, cert.states_violation)


def test_bad_input_names_the_field():
    env, model, task, x0 = _setup(VDP, VDP.scenarios[0])
    Q, R = np.eye(2), np.eye(1)
    cases = [
        (dict(steps=0), "steps"), (dict(x0=[1.0]), "x0"), (dict(x0=[np.nan, 0.0]), "x0"),
        (dict(Q=np.eye(3)), "Q"), (dict(R="a"), "R"), (dict(shooting="collocation"), "shooting"),
        (dict(n_random=-1), "n_random"), (dict(stage2_tol=-1.0), "stage2_tol"), (dict(task=object()), "task"),
        (dict(starts=("zero", "sideways")), "starts"), (dict(starts="zero"), "starts"), (dict(starts=()), "starts"),
    ]
    for change, field in cases:
        args = dict(model=model, task=task, x0=x0, steps=5, Q=Q, R=R)
        args.update(change)
        with pytest.raises(ValueError, match=field):
            certify_scenario(**args)
    with pytest.raises(ValueError, match="scenarios: unknown scenario 'nope'"):
        certify_experiment(VDP, cache=False, scenarios=["nope"])
    with pytest.raises(ValueError, match="options: unknown option 'horizon'"):
        certify_experiment(VDP, cache=False, horizon=3)
    with pytest.raises(ValueError, match="shooting"):
        certify_experiment(VDP, cache=False, shooting="bad")
    env.close()


def test_cli_certify_writes_scenarios_csv(tmp_path, capsys):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text("name: tiny\nenv: {id: rkmpc_bench/Duffing-v0}\nepisode_steps: 6\n"
                   "scenarios:\n  - {name: case2, initial_state: [-0.5, -2.0], target: [0.0, 0.0]}\n"
                   "controllers: [nominal-kmpc]\n")
    assert main(["certify", str(cfg), "-o", str(tmp_path / "res"), "--no-cache", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "case2" in text and "v*" in text
    table = pd.read_csv(tmp_path / "res" / "scenarios.csv")
    assert table["scenario"].tolist() == ["case2"] and (tmp_path / "res" / "certificates.json").exists()
    assert main(["certify", str(tmp_path / "missing.yaml")]) == 2


def test_stage2_overshooting_its_bound_is_retried_tightened(monkeypatch):
    """IPOPT may stop with path constraints violated by up to its ``constr_viol_tol`` (1e-4), more than
    ``tau``: such a stage 2 is solved once more at a tightened bound and accepted if that one passes.

    The overshoot is made here by loosening the first stage-2 bound by 5e-5 (what IPOPT did on the
    quadrotor's speed limit, 3.2e-5); ``target_near``'s cost-optimal path rides ``y_p <= 0.75``.
    """
    import rkmpc_bench.certify as certify

    exp = replace(STRESS, episode_steps=SHORT_STEPS)
    sc = next(s for s in exp.scenarios if s.name == "target_near")
    env, model, task, x0 = _setup(exp, sc)
    Q, R = exp.cost.matrices(task)
    calls = []
    original = certify._Transcription.solve_cost

    def overshooting(self, U0, bound):
        calls.append(bound)
        return original(self, U0, bound + 5e-5 if len(calls) == 1 else bound)

    monkeypatch.setattr(certify._Transcription, "solve_cost", overshooting)
    cert = certify_scenario(model, task, x0, exp.episode_steps, Q, R, starts=("zero",))
    assert cert.min_violation < -0.5 and len(calls) == 2
    assert calls[0] == 0.0 and -1e-3 < calls[1] < 0.0                 # tightened by twice the overshoot
    assert "retried at bound" in cert.status_cost
    assert cert.oracle_violation <= cert.violation_bound
    env.close()
