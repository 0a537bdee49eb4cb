"""Quadrotor speed: env control steps per second, and per-step MPC wall and solver time.

    python benchmarks/bench_quadrotor.py                      # everything (a few minutes)
    python benchmarks/bench_quadrotor.py --skip-controllers   # the env only (seconds)
    python benchmarks/bench_quadrotor.py --steps 40 --configs quadrotor_waypoint_more_data

Env: ``QuadrotorEnv`` constructed directly ("bare") and through ``gym.make``
(with the default wrappers, i.e. the passive env checker, order enforcing and
the 400-step ``TimeLimit``; and with ``disable_env_checker=True``, which is
what the runner uses). Actions are i.i.d. uniform in ``[-1, 1]^4`` (the
paper's random control; the drone tumbles); an episode is reset after 200
steps or on termination. Only ``step`` calls are timed, resets are not. One
control step is 12 pybullet steps of 1/240 s (``t_s = 0.05`` s).

Controllers: for each config, one dataset is collected exactly as the runner
does it (the config's ``data`` block, the scenario's initial state and
target, the given seed); then every Koopman MPC of the config (and each of
``nominal-kmpc``, ``rkmpc-paper``, ``rkmpc`` that the config does not list,
built from the config's ``controller_defaults``) is fitted and flies one
closed-loop episode of ``--steps`` steps from the scenario's initial state. Per step: the wall time around ``act`` (as the
runner measures it; it includes refits, data-point selection and every
fallback solve) and the solver's own time (summed over the problems solved
in that step). The first step is shown apart (it includes CVXPY's one-off
canonicalisation). Goals printed alongside: >= 1,000 env steps/s, robust
controllers' mean wall time < 20 ms; the paper (Table I, an i7-10510 laptop)
reports 79 ms mean and 1.18 s max for RK-MPC on this task.

The machine may be shared: the load average before and after is printed.
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

ROBUST = ("rkmpc-paper", "rkmpc")
KOOPMAN = ("nominal-kmpc", "rkmpc-paper", "rkmpc")


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _time_env(env, n_steps: int, seed: int = 0) -> float:
    """Control steps per second of ``env`` under i.i.d. uniform actions (steps only are timed)."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, size=(n_steps, 4))
    env.reset(seed=seed)
    elapsed, k = 0.0, 0
    for i in range(n_steps):
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(actions[i])
        elapsed += time.perf_counter() - t0
        k += 1
        if terminated or truncated or k >= 200:
            env.reset(seed=seed + i + 1)
            k = 0
    return n_steps / elapsed


def bench_env(n_steps: int) -> None:
    import gymnasium as gym

    import rkmpc_bench  # noqa: F401  (registers the envs)
    from rkmpc_bench.envs.quadrotor import QuadrotorEnv

    print(f"== env: {n_steps} control steps each (12 physics steps of 1/240 s per control step)")
    cases = [
        ("bare QuadrotorEnv()", lambda: QuadrotorEnv()),
        ("gym.make (default wrappers)", lambda: gym.make("rkmpc_bench/Quadrotor-v0")),
        ("gym.make (disable_env_checker)", lambda: gym.make("rkmpc_bench/Quadrotor-v0", disable_env_checker=True)),
    ]
    envs = [(label, make()) for label, make in cases]
    rates = {label: [] for label, _ in envs}
    try:
        for _, env in envs:
            _time_env(env, 200)  # warm-up
        for rep in range(3):  # interleaved, so that a change of load hits every case alike
            for label, env in envs:
                rates[label].append(_time_env(env, n_steps, seed=rep))
    finally:
        for _, env in envs:
            env.close()
    for label, _ in envs:
        med, best = float(np.median(rates[label])), max(rates[label])
        ok = "meets" if med >= 1000 else "MISSES"
        print(f"  {label:32s} {med:8.0f} steps/s median of 3 (best {best:.0f}; "
              f"{1e6 / med:.0f} us/step)  [{ok} the 1,000 steps/s goal]")


def _koopman_specs(exp):
    """The config's Koopman MPC specs; each of the three it does not list, with the config's defaults."""
    from rkmpc_bench.config import ControllerSpec

    specs = [c for c in exp.controllers if c.name in KOOPMAN]
    listed = {c.name for c in specs}
    defaults = dict(exp.controllers[0].defaults)
    for name in KOOPMAN:
        if name not in listed:
            specs.append(ControllerSpec(name, f"{name} (not in config)", {}, defaults))
    order = {name: i for i, name in enumerate(KOOPMAN)}
    return sorted(specs, key=lambda c: order[c.name])


def bench_controllers(config: str, n_steps: int, seed: int) -> None:
    from rkmpc_bench import load_config
    from rkmpc_bench.controllers.base import SOLVED_STATUSES
    from rkmpc_bench.data import collect
    from rkmpc_bench import make_env

    exp = load_config(config)
    exp = replace(exp, episode_steps=max(exp.episode_steps, n_steps))
    sc = exp.scenarios[0]
    env = make_env(exp)
    try:
        t0 = time.perf_counter()
        ds = collect(env, exp.data.trajectories, exp.data.steps, seed, policy=exp.data.make_policy(env),
                     reset_options=sc.reset_options(), action_scale=exp.data.action_scale)
        t_data = time.perf_counter() - t0
        policy = exp.data.policy if exp.data.policy == "random" else (
            f"{exp.data.policy['controller']} + noise {exp.data.policy.get('noise', 0.0)}")
        print(f"== {exp.name}: scenario {sc.name}, seed {seed}, N_D = {ds.n_transitions} "
              f"({exp.data.trajectories} x {exp.data.steps}, {policy}; collected in {t_data:.2f} s), "
              f"{n_steps} closed-loop steps")
        print(f"  {'controller':30s} {'fit s':>7s} {'1st ms':>8s} | {'wall ms: mean':>13s} {'p50':>7s} "
              f"{'p95':>7s} {'max':>7s} | {'solver ms: mean':>15s} {'max':>7s} | {'solved':>6s} {'fallback':>8s}")
        for spec in _koopman_specs(exp):
            ctrl = spec.make()
            t0 = time.perf_counter()
            try:
                ctrl.fit(ds)
            except Exception as exc:  # reported, the benchmark goes on
                print(f"  {spec.label:30s} fit failed: {type(exc).__name__}: {exc}")
                continue
            t_fit = time.perf_counter() - t0
            obs, _ = env.reset(seed=seed, options=sc.reset_options())
            task = env.unwrapped.task
            ctrl.reset(np.asarray(obs, dtype=float), task)
            wall, solver, solved, fallback = [], [], 0, 0
            for _ in range(n_steps):
                t0 = time.perf_counter()
                u = ctrl.act(np.asarray(obs, dtype=float))
                wall.append(time.perf_counter() - t0)
                st = ctrl.last_stats
                solver.append(st.solver_time_s)
                solved += st.status in SOLVED_STATUSES
                fallback += bool(st.fallback)
                obs, _, terminated, truncated, _ = env.step(np.asarray(u, dtype=float))
                if terminated or truncated:
                    break
            w = 1e3 * np.asarray(wall)
            s = 1e3 * np.asarray(solver, dtype=float)
            rest = w[1:] if w.size > 1 else w
            srest = s[1:] if s.size > 1 else s
            k = len(w)
            goal = ""
            if spec.name in ROBUST:
                goal = "  [meets <20 ms]" if rest.mean() < 20 else "  [MISSES <20 ms]"
            print(f"  {spec.label:30s} {t_fit:7.2f} {w[0]:8.1f} | {rest.mean():13.1f} {np.median(rest):7.1f} "
                  f"{np.percentile(rest, 95):7.1f} {rest.max():7.1f} | {np.nanmean(srest):15.1f} "
                  f"{np.nanmax(srest):7.1f} | {solved:3d}/{k:<3d} {fallback:4d}/{k:<3d}{goal}")
    finally:
        env.close()
    print("  (statistics over steps 2..end; 'solved' = main problem solved, 'fallback' = action from a fallback;"
          " paper Table I: RK-MPC 62/79/1184 ms min/mean/max, nominal 27/36/217 ms)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env-steps", type=int, default=5000, help="env steps per timing repeat")
    parser.add_argument("--steps", type=int, default=60, help="closed-loop steps per controller")
    parser.add_argument("--seed", type=int, default=0, help="data and episode seed")
    parser.add_argument("--configs", nargs="+", default=["quadrotor_waypoint", "quadrotor_waypoint_more_data"],
                        help="configs (shipped names or YAML paths) whose data and MPCs are timed")
    parser.add_argument("--skip-env", action="store_true")
    parser.add_argument("--skip-controllers", action="store_true")
    args = parser.parse_args(argv)

    import cvxpy
    import pybullet  # noqa: F401

    print(f"cpus: {os.cpu_count()}, load average before: {load()}, cvxpy {cvxpy.__version__}")
    t0 = time.perf_counter()
    if not args.skip_env:
        bench_env(args.env_steps)
    if not args.skip_controllers:
        for cfg in args.configs:
            bench_controllers(cfg, args.steps, args.seed)
    print(f"load average after: {load()}; total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
