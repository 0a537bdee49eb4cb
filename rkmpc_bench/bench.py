"""``rkmpc-bench bench``: per-step compute time of every controller, against a rebuild-each-step baseline.

For each scenario x seed of a config (the training data collected as the
runner does) and each controller, one closed-loop episode is run as the
controller is configured (by default on the numeric layer: condensed problem
data from numpy handed to the solver's own API, :mod:`controllers.solvers`).
Every solve of the episode is recorded through the controller's public
``on_solve`` hook (the CVXPY reference problem of the
solve, :meth:`KoopmanMPC.reference_problem`, and its parameter values). Then,
on the *same* recorded data, the baseline solves the same problems the way
Table I's figures look like: a new CVXPY problem is constructed every step
from numpy data (every ``Parameter`` replaced by a constant of its value,
the expression tree built anew) and solved by ``Problem.solve`` (full
canonicalisation). Its solutions are compared with the controller's.

Per step (times in ms):

* ``wall``: the latency, around ``act()`` (``time.perf_counter``), measured by
  the runner's own loop (:func:`rkmpc_bench.runner.run_episode`, whose
  ``on_step`` hook collects the rows); the recording hook's own time is
  subtracted. The first step of each episode is reported apart
  (``first_ms``), the statistics are over the others.
* ``cpu``: the thread's CPU time around ``act()`` (``time.thread_time``),
  insensitive to other processes on the machine.
* ``update``: around ``observe()`` (the online learning from the transition
  into the step, before its ``act``); ``cycle = update + wall``.
* ``solver``: the solver's own reported time, summed over the step's solves
  (see :mod:`controllers.solvers` for what each solver's figure includes).
* ``solve_wall``: wall time inside the step's solve calls (numeric layer or ``solve_problem``).
* ``dpp``: the current plain path for comparison, ``solve_problem`` on the
  DPP problem (CVXPY's cached canonicalisation, ``Problem.solve``), timed on
  the same recorded data; ``dpp_mean_ms`` is the step with that solve path.
* ``baseline``: the baseline's construction + ``solve`` wall time for the same
  solves; ``baseline_step`` = ``wall - solve_wall + baseline`` (the step as
  it would be with the baseline's solve path). ``baseline_status_agree``: share
  of steps whose solves got the same outcome (both solved, or both unsolved); ``baseline_max_du``: largest
  input-plan difference over the solves both paths solved to ``optimal``.

Ratios: ``overhead = mean wall / mean solver``; ``speedup = mean baseline_step /
mean wall``; ``speedup_solve = mean baseline / mean solve_wall``;
``max/median`` of the steps after the first.

The machine (CPU model, core count, load average before and after, package
versions from :func:`rkmpc_bench.io.environment_record`) goes with the figures.

* ``own``: ``wall - solve_wall``, the controller's own work per step outside
  the solve calls (lifting, data-point selection and, for ``rkmpc``, the
  online refit, Lipschitz bound, tube coefficients and steady state);
  ``solve_overhead = mean solve_wall / mean solver`` is the overhead of the
  solve path alone (parameter push, solver call, unpacking).

A controller without problems (``pid-hover``) is timed around ``act`` only.
``native`` says whether every solve went through the numeric layer.

For OSQP the ``cvxpy-DPP`` column calls CVXPY with ``warm_start=False``:
CVXPY's in-place OSQP updates can be rejected by OSQP 1.1's data validation
(it prints ``osqp_update_data_vec: Problem data validation``) and then answer
for stale data; a fresh setup per solve is CVXPY's correct path there.
"""
from __future__ import annotations

import gc
import json
import os
import time
from dataclasses import replace
from pathlib import Path

import cvxpy as cp
import numpy as np
import pandas as pd

from rkmpc_bench.controllers.base import SOLVED_STATUSES

__all__ = ["run_bench", "add_cli", "GOALS", "rebuild_problem", "check_goals", "format_table"]

#: Targets the figures are reported against (the latency is the wall time around ``act``).
GOALS = {
    "overhead_max": 1.3,        # per-step latency <= 1.3 x solver time, every controller that solves
    "nominal_mean_ms_max": 0.3,  # nominal-kmpc, mean latency on Duffing
    "robust_mean_ms_max": 0.4,  # fastest robust controller, mean latency on Duffing
    "rkmpc_mean_ms_max": 1.0,   # default rkmpc, mean latency on Duffing
    "rkmpc_mean_ms_max_quadrotor": 1.5,  # ... and on the quadrotor
    "speedup_min": 8.0,         # >= 8x faster than rebuild-each-step
    "max_over_median_max": 5.0, # max step (after the first) < 5 x median
}

#: Controllers added to a config's list unless it has them (label, name, params): problem (7) with DAQP
#: (a dense active-set QP solver) beside the config's ECOS, and the QP variant of rkmpc with OSQP
#: (warm-started, as the speed issue asks) and with DAQP, and rkmpc with its DAQP models kept and warm-started.
EXTRA_CONTROLLERS = (
    ("nominal-kmpc-daqp", "nominal-kmpc", {"solver": "DAQP"}),
    ("rkmpc-qp", "rkmpc-qp", {"solver": "OSQP"}),
    ("rkmpc-qp-daqp", "rkmpc-qp", {"solver": "DAQP"}),
    # rkmpc with one DAQP model per layer, updated in place and warm-started from the last working set
    ("rkmpc-warm", "rkmpc", {"qp_solver": {"name": "DAQP", "reuse": True}}),
)


# --------------------------------------------------------------------------- baseline
def _rebuild(expr, memo):
    """A new expression tree equal to ``expr`` with every Parameter replaced by a constant of its value."""
    from cvxpy.expressions.leaf import Leaf

    key = id(expr)
    if key in memo:
        return memo[key]
    if isinstance(expr, cp.Parameter):
        out = cp.Constant(np.array(expr.value, dtype=float))
    elif isinstance(expr, Leaf):
        out = expr  # variables (shared, so the solution lands in the same Variables) and constants
    else:
        out = expr.copy([_rebuild(a, memo) for a in expr.args])
    memo[key] = out
    return out


def rebuild_problem(problem: cp.Problem) -> cp.Problem:
    """The same problem built anew from numpy data: no ``Parameter`` left, so ``solve`` canonicalises from scratch."""
    memo: dict = {}
    obj = type(problem.objective)(_rebuild(problem.objective.expr, memo))
    cons = [c.copy([_rebuild(a, memo) for a in c.args]) for c in problem.constraints]
    return cp.Problem(obj, cons)


def _dpp_solve(problem: cp.Problem, params: dict, solver: str, options: dict) -> float:
    """Wall time of the plain CVXPY path on the recorded data: ``Problem.solve`` of the DPP problem (cached chain)."""
    import warnings

    for p, v in params.items():
        p.save_value(v)
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            opts = {"warm_start": False, **options} if solver == "OSQP" else options  # see the module docstring
            cp.Problem.solve(problem, solver=solver, **opts)
    except (cp.SolverError, ArithmeticError, ValueError):
        pass
    return time.perf_counter() - t0


def _baseline_solve(problem: cp.Problem, params: dict, solver: str, options: dict):
    """Set the recorded parameter values, rebuild and solve; ``(status, solver_time_s, wall_s, u_value)``."""
    from rkmpc_bench.controllers.mpc import INACCURATE_TOL, max_constraint_residual

    for p, v in params.items():
        p.save_value(v)
    t0 = time.perf_counter()
    fresh = rebuild_problem(problem)
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fresh.solve(solver=solver, **options)
        status = str(fresh.status)
    except (cp.SolverError, ArithmeticError, ValueError):
        status = "solver_error"
    wall = time.perf_counter() - t0
    if status == "optimal_inaccurate" and max_constraint_residual(fresh) > INACCURATE_TOL:
        status = "inaccurate_rejected"
    st = fresh.solver_stats
    t = float("nan")
    if st is not None and st.solve_time is not None:
        t = float(st.solve_time)
        if solver == "ECOS" and st.setup_time is not None:
            t += float(st.setup_time)  # same definition as the numeric layer (ECOS: setup + solve)
    return status, t, wall


# --------------------------------------------------------------------------- solve plumbing
def _is_robust(controller) -> bool:
    """Whether a controller is one of the robust Koopman MPCs (the goals single them out)."""
    from rkmpc_bench.controllers.rkmpc import RobustKoopmanMPC
    from rkmpc_bench.controllers.rkmpc_paper import PaperRobustKoopmanMPC

    return isinstance(controller, (RobustKoopmanMPC, PaperRobustKoopmanMPC))


def _solver_of(controller, problem) -> tuple[str, dict]:
    """The ``(solver, options)`` a controller uses for one of its CVXPY problems (its settings' name and options)."""
    settings = controller.solver_for(problem)   # only Koopman MPCs have on_solve, and each has solver_for
    return settings.name, settings.options


class _Recorder:
    """Records a controller's solves through its public ``on_solve`` hook (:class:`KoopmanMPC`) and times itself.

    Each record is ``(problem, parameter values, solver, options, status, solver time, input plan)``,
    with ``problem`` the CVXPY reference of the solve (what the baseline rebuilds).
    """

    def __init__(self, controller):
        self.controller = controller
        self.step_solves: list = []
        self.hook_time = 0.0
        self.solve_wall = 0.0
        self.solvers: dict = {}      # solver names used, in order
        self.native = True
        self.attached = False

    def attach(self) -> None:
        if hasattr(self.controller, "on_solve"):
            self.controller.on_solve = self.record
            self.attached = True

    def record(self, problem, settings, out, wall) -> None:
        h0 = time.perf_counter()
        c = self.controller
        numeric = settings is not None
        if numeric:
            problem = c.reference_problem(problem)
            solver, options = settings.name, settings.options
            status, t = out.status, out.solver_time_s
        else:
            solver, options = _solver_of(c, problem)
            status, t = out
        snap = {p: np.array(p.value, dtype=float) for p in problem.parameters() if p.value is not None}
        u_var = _input_variable(c, problem)
        if numeric:
            u = None if out.x is None or u_var is None else out.x[:u_var.size].reshape(u_var.shape, order="F")
        else:
            u = None if u_var is None or u_var.value is None else np.array(u_var.value)
        self.step_solves.append((problem, snap, solver, options, status, t, u))
        self.solvers.setdefault(solver, None)
        self.native &= numeric
        self.solve_wall += wall
        self.hook_time += time.perf_counter() - h0

    def detach(self) -> None:
        if self.attached:
            self.controller.on_solve = None
            self.attached = False

    def new_step(self) -> None:
        self.step_solves = []
        self.hook_time = 0.0
        self.solve_wall = 0.0


def _input_variable(controller, problem):
    """The input-plan variable of ``problem`` (named ``u``), to compare the baseline's solution."""
    for v in problem.variables():
        if v.name() == "u":
            return v
    return None


# --------------------------------------------------------------------------- episodes
def _episode(env, controller, scenario, seed, n_steps, baseline: bool):
    """One closed-loop episode through the runner's loop (:func:`rkmpc_bench.runner.run_episode`); per-step rows."""
    from rkmpc_bench.runner import run_episode

    rec = _Recorder(controller)
    rows, solves = [], []

    def on_step(t, row, stats):
        hook = rec.hook_time       # the recorder's own time, inside the timed act
        rows.append({"t": t, "wall_s": row["wall_time_s"] - hook, "cpu_s": row["cpu_time_s"] - hook,
                     "update_s": row["update_time_s"], "solver_s": float(stats.solver_time_s),
                     "solve_wall_s": rec.solve_wall, "n_solves": len(rec.step_solves), "status": stats.status,
                     "fallback": stats.fallback, "tracking_error": row["tracking_error"],
                     "violation": row["violation"]})
        solves.append(rec.step_solves)
        rec.new_step()

    rec.attach()
    try:
        steps, _, _ = run_episode(env, controller, scenario, seed, n_steps, tube_check_every=0, on_step=on_step)
    finally:
        rec.detach()
    final_error = float(steps[-1]["tracking_error"])
    used = (list(rec.solvers), rec.native)
    if baseline:
        for row, step in zip(rows, solves):
            b_wall, b_solver, agree, du, dpp = 0.0, 0.0, True, 0.0, 0.0
            for problem, snap, solver, options, status, _, u in step:
                dpp += _dpp_solve(problem, snap, solver, options)
                st, bt, bw = _baseline_solve(problem, snap, solver, options)
                b_wall += bw
                b_solver += bt if np.isfinite(bt) else 0.0
                # the same outcome: both solved, or both unsolved (under an iteration budget 'user_limit'
                # and 'infeasible' both mean "next layer")
                agree &= (st == status) or ((st in SOLVED_STATUSES) == (status in SOLVED_STATUSES))
                ub = _input_variable(controller, problem)
                # compared where both solved (an iterate cut off at an iteration limit is no answer)
                if status == st == "optimal" and u is not None and ub is not None and ub.value is not None:
                    du = max(du, float(np.max(np.abs(ub.value - u))))
            row.update(baseline_s=b_wall, baseline_solver_s=b_solver, status_agree=agree, max_du=du, dpp_s=dpp)
    return rows, final_error, used


def _machine() -> dict:
    from .io import environment_record

    rec = environment_record()
    try:
        rec["load_avg"] = os.getloadavg()[0]
    except OSError:
        rec["load_avg"] = float("nan")
    return rec


def _specs(exp, extra):
    from rkmpc_bench.config import ControllerSpec

    specs = list(exp.controllers)
    have = {s.label for s in specs}
    for label, name, params in extra:
        if label not in have:
            specs.append(ControllerSpec(name=name, label=label, params=dict(params),
                                        defaults=dict(specs[0].defaults) if specs else {}))
    return specs


def run_bench(config="duffing_paper", seeds=3, steps: int | None = None, controllers=None,
              baseline: bool = True, extra=EXTRA_CONTROLLERS, progress: bool = False,
              return_steps: bool = False):
    """Benchmark every controller of a config; one row per env x controller (see the module docstring).

    Parameters
    ----------
    config : str, Path or Experiment
        A YAML file, a shipped config name or a loaded experiment.
    seeds : int or sequence of int
        ``N`` for seeds ``0..N-1``, or the seeds.
    steps : int, optional
        Steps per episode (default: the config's ``episode_steps``).
    controllers : sequence of str, optional
        Keep only the controllers with one of these labels or names (``nominal-kmpc`` keeps every entry of that name).
    baseline : bool
        Also time the rebuild-each-step baseline on the recorded solves.
    extra : sequence of (label, name, params)
        Controllers added unless the config has a controller with that label
        (default: :data:`EXTRA_CONTROLLERS`, ``rkmpc-qp`` with OSQP and with DAQP).
    return_steps : bool
        Also return the per-step table.

    Returns
    -------
    pandas.DataFrame (and the per-step DataFrame when ``return_steps``).
    The machine record is in ``df.attrs["machine"]``.
    """
    from rkmpc_bench.config import Experiment, load_config, validate_experiment
    from rkmpc_bench.runner import make_controller_for

    exp = config if isinstance(config, Experiment) else load_config(config)
    seed_list = tuple(range(int(seeds))) if isinstance(seeds, (int, np.integer)) else tuple(int(s) for s in seeds)
    exp = replace(exp, seeds=seed_list, controllers=tuple(_specs(exp, extra)))
    if steps is not None:
        exp = replace(exp, episode_steps=int(steps))
    if controllers:
        keep = set(controllers)
        exp = replace(exp, controllers=tuple(s for s in exp.controllers if s.label in keep or s.name in keep))
    validate_experiment(exp)
    machine = _machine()
    load_before = machine["load_avg"]
    step_rows = []
    envs: dict = {}
    try:
        for sc in exp.scenarios:
            env = _env_for(exp, sc, envs)
            for seed in exp.seeds:
                dataset = _collect(exp, env, sc, seed)
                for spec in exp.controllers:
                    controller = make_controller_for(spec, env, exp.env.id)   # an oracle gets the true model
                    controller.fit(dataset)
                    gc.collect()
                    rows, final_error, (solvers, native) = _episode(env, controller, sc, seed, exp.episode_steps,
                                                                    baseline)
                    reached = final_error < exp.reach_tol
                    robust = _is_robust(controller)
                    for r in rows:
                        r.update(env=exp.env.id, controller=spec.label, scenario=sc.name, seed=seed, robust=robust,
                                 # the solvers its problems use (every layer of the calibrated rkmpc is a QP)
                                 solver="+".join(solvers or [getattr(getattr(controller, "solver", None), "name", "-")]),
                                 final_error=final_error, reached=reached, native=native)
                    step_rows.extend(rows)
                    if progress:
                        print(f"  {sc.name} seed {seed} {spec.label}: {len(rows)} steps", flush=True)
    finally:
        for env in envs.values():
            env.close()
    machine["load_avg_after"] = _machine()["load_avg"]
    machine["load_avg_before"] = load_before
    steps_df = pd.DataFrame(step_rows)
    df = _summarise(steps_df, baseline)
    for key in ("cpu", "cpu_count", "python", "load_avg_before", "load_avg_after"):
        df[key] = machine.get(key)
    for pkg in ("cvxpy", "ecos", "clarabel", "osqp", "daqp", "numpy", "scipy"):
        df[pkg] = machine["packages"].get(pkg)
    df.attrs["machine"] = machine
    return (df, steps_df) if return_steps else df


def _env_for(exp, sc, envs):
    """One env per distinct scenario env_kwargs, made as the runner makes it."""
    from rkmpc_bench.config import make_env

    key = repr(sorted(getattr(sc, "env_kwargs", {}).items()))
    if key not in envs:
        envs[key] = make_env(exp, sc)
    return envs[key]


def _collect(exp, env, sc, seed):
    """The seed's training data, collected as the runner collects it."""
    from rkmpc_bench.data import collect

    kwargs = {}
    make_policy = getattr(exp.data, "make_policy", None)
    if make_policy is not None:
        kwargs["policy"] = make_policy(env)
    return collect(env, exp.data.trajectories, exp.data.steps, seed, reset_options=sc.reset_options(),
                   action_scale=exp.data.action_scale, **kwargs)


def _resolve(spec):
    from rkmpc_bench.controllers.registry import resolve_controller

    return resolve_controller(spec.name)


def _summarise(steps: pd.DataFrame, baseline: bool) -> pd.DataFrame:
    out = []
    for (env, ctrl), g in steps.groupby(["env", "controller"], sort=False):
        first = g[g.t == 0]
        rest = g[g.t > 0]
        w = 1e3 * rest.wall_s.to_numpy()
        sv = 1e3 * rest.solver_s.to_numpy()
        row = {
            # the solvers used in any of its episodes (a fallback layer may act in some only)
            "env": env, "controller": ctrl, "solver": "+".join(dict.fromkeys("+".join(g.solver.unique()).split("+"))),
            "native": bool(g.native.all()),
            "robust": bool(g.robust.iloc[0]) if "robust" in g else False,
            "episodes": int(first.shape[0]), "steps": int(rest.shape[0]),
            "first_ms": 1e3 * float(first.wall_s.mean()),
            "wall_min_ms": float(np.min(w)), "wall_median_ms": float(np.median(w)),
            "wall_mean_ms": float(np.mean(w)), "wall_p95_ms": float(np.percentile(w, 95)),
            "wall_max_ms": float(np.max(w)),
            "cpu_mean_ms": 1e3 * float(rest.cpu_s.mean()), "cpu_median_ms": 1e3 * float(rest.cpu_s.median()),
            "cpu_p95_ms": 1e3 * float(rest.cpu_s.quantile(0.95)), "cpu_max_ms": 1e3 * float(rest.cpu_s.max()),
            "cpu_max_over_median": float(rest.cpu_s.max() / rest.cpu_s.median()),
            "solver_mean_ms": float(np.mean(sv)), "solver_median_ms": float(np.median(sv)),
            # the update (around observe, before each act) and the cycle update + act that must fit in dt
            "update_mean_ms": 1e3 * float(rest.update_s.mean()), "update_max_ms": 1e3 * float(rest.update_s.max()),
            "cycle_mean_ms": float(np.mean(w + 1e3 * rest.update_s.to_numpy())),
            "cycle_max_ms": float(np.max(w + 1e3 * rest.update_s.to_numpy())),
            "solve_wall_mean_ms": 1e3 * float(rest.solve_wall_s.mean()),
            "own_mean_ms": float(np.mean(w - 1e3 * rest.solve_wall_s.to_numpy())),
            "solve_overhead": float(1e3 * rest.solve_wall_s.mean() / np.mean(sv)) if np.mean(sv) > 0 else float("nan"),
            "solves_per_step": float(rest.n_solves.mean()),
            "overhead": float(np.mean(w) / np.mean(sv)) if np.mean(sv) > 0 else float("nan"),
            "overhead_median": float(np.median(w) / np.median(sv)) if np.median(sv) > 0 else float("nan"),
            "max_over_median": float(np.max(w) / np.median(w)),
            "reach_rate": float(first.reached.mean()),
            "final_error_median": float(first.final_error.median()),
            "max_violation": float(g.violation.max()),
            "fallback_rate": float((g.fallback != "").mean()),
        }
        if baseline and "baseline_s" in g:
            b = 1e3 * rest.baseline_s.to_numpy()
            b_step = w - 1e3 * rest.solve_wall_s.to_numpy() + b
            row.update({
                "baseline_mean_ms": float(np.mean(b_step)), "baseline_median_ms": float(np.median(b_step)),
                "baseline_max_ms": float(np.max(b_step)),
                "baseline_solve_mean_ms": float(np.mean(b)),
                "baseline_solver_mean_ms": 1e3 * float(rest.baseline_solver_s.mean()),
                "speedup": float(np.mean(b_step) / np.mean(w)),
                "speedup_solve": (float(np.mean(b) / (1e3 * rest.solve_wall_s.mean()))
                                  if rest.solve_wall_s.mean() > 0 else float("nan")),
                "baseline_status_agree": float(g.status_agree.mean()),
                "baseline_max_du": float(g.max_du.max()),
                "dpp_mean_ms": float(np.mean(w - 1e3 * rest.solve_wall_s.to_numpy() + 1e3 * rest.dpp_s.to_numpy())),
                "speedup_vs_dpp": float(np.mean(w - 1e3 * rest.solve_wall_s.to_numpy() + 1e3 * rest.dpp_s.to_numpy())
                                        / np.mean(w)),
            })
        out.append(row)
    return pd.DataFrame(out)


# --------------------------------------------------------------------------- report
def check_goals(df: pd.DataFrame) -> list[tuple[str, bool, str]]:
    """``(goal, met, detail)`` for each goal of :data:`GOALS`."""
    res = []
    solving = df[df.solver_mean_ms > 0]    # the solver-time goals concern controllers that solve problems
    for _, r in solving.iterrows():
        res.append((f"{r.controller}: latency <= {GOALS['overhead_max']}x solver",
                    bool(r.overhead <= GOALS["overhead_max"]),
                    f"{r.overhead:.2f}x (median {r.overhead_median:.2f}x); solve path alone {r.solve_overhead:.2f}x, "
                    f"the controller's own work in act {r.own_mean_ms:.2f} ms/step, update {r.update_mean_ms:.2f} "
                    f"ms/step apart"))
    for env_key, env_name, goals in (("Duffing", "Duffing", (("nominal-kmpc", "nominal_mean_ms_max"),
                                                            ("rkmpc", "rkmpc_mean_ms_max"))),
                                     ("Quadrotor", "quadrotor", (("rkmpc", "rkmpc_mean_ms_max_quadrotor"),))):
        here = df[df.env.str.contains(env_key)]
        robust = here[here.robust]
        if len(robust) and env_key == "Duffing":
            best = robust.loc[robust.wall_mean_ms.idxmin()]
            res.append((f"fastest robust controller <= {GOALS['robust_mean_ms_max']} ms mean latency ({env_name})",
                        bool(best.wall_mean_ms <= GOALS["robust_mean_ms_max"]),
                        f"{best.controller}: {best.wall_mean_ms:.2f} ms (CPU {best.cpu_mean_ms:.2f} ms; "
                        f"+ update {best.update_mean_ms:.2f} ms = cycle {best.cycle_mean_ms:.2f} ms)"))
        for label, key in goals:
            row = here[here.controller == label]
            if len(row):
                r = row.iloc[0]
                res.append((f"{label} <= {GOALS[key]} ms mean latency ({env_name})",
                            bool(r.wall_mean_ms <= GOALS[key]),
                            f"{r.wall_mean_ms:.2f} ms (CPU {r.cpu_mean_ms:.2f} ms; + update {r.update_mean_ms:.2f} ms "
                            f"= cycle {r.cycle_mean_ms:.2f} ms)"))
    if "speedup" in df:
        for _, r in solving.iterrows():
            res.append((f"{r.controller}: >= {GOALS['speedup_min']:.0f}x faster than rebuild-each-step",
                        bool(r.speedup >= GOALS["speedup_min"]),
                        f"{r.speedup:.1f}x per step, {r.speedup_solve:.1f}x on the solve path "
                        f"(at most {r.baseline_mean_ms / r.solver_mean_ms:.1f}x with zero overhead: "
                        f"rebuild {r.baseline_mean_ms:.2f} ms / solver {r.solver_mean_ms:.2f} ms)"))
    for _, r in solving.iterrows():
        res.append((f"{r.controller}: max step < {GOALS['max_over_median_max']:.0f}x median",
                    bool(r.max_over_median < GOALS["max_over_median_max"]),
                    f"{r.max_over_median:.1f}x (CPU time: {r.cpu_max_over_median:.1f}x)"))
    return res


def format_table(df: pd.DataFrame) -> str:
    """A readable table of the main figures (ms)."""
    cols = {
        "controller": "controller", "solver": "solver", "steps": "steps", "first_ms": "first",
        "wall_min_ms": "min", "wall_median_ms": "median", "wall_mean_ms": "mean", "wall_p95_ms": "p95",
        "wall_max_ms": "max", "cpu_mean_ms": "cpu mean", "cpu_max_ms": "cpu max", "solver_mean_ms": "solver mean",
        "overhead": "wall/solver", "solve_overhead": "solve/solver", "own_mean_ms": "own",
        "max_over_median": "max/med", "cpu_max_over_median": "cpu max/med",
        "update_mean_ms": "update mean", "cycle_mean_ms": "cycle mean",
    }
    if "speedup" in df:
        cols.update({"baseline_mean_ms": "rebuild mean", "speedup": "speedup", "speedup_solve": "speedup(solve)",
                     "dpp_mean_ms": "cvxpy-DPP mean", "speedup_vs_dpp": "vs DPP",
                     "baseline_max_du": "max|du| vs rebuild"})
    cols.update({"reach_rate": "reached", "fallback_rate": "fallback"})
    view = df[list(cols)].rename(columns=cols)
    fmt = {c: (lambda v: f"{v:.2f}") for c in view.columns if c not in ("controller", "solver", "steps")}
    fmt["max|du| vs rebuild"] = lambda v: f"{v:.1e}"
    fmt["reached"] = lambda v: f"{100 * v:.0f}%"
    fmt["fallback"] = lambda v: f"{100 * v:.0f}%"
    for c, f in fmt.items():
        if c in view:
            view[c] = view[c].map(f)
    return view.to_string(index=False)


def format_report(df: pd.DataFrame) -> str:
    m = df.attrs.get("machine", {})
    pk = m.get("packages", {})
    lines = [
        f"machine: {m.get('cpu')} x {m.get('cpu_count')} cores, Python {m.get('python')}, "
        f"load average {m.get('load_avg_before', float('nan')):.2f} before / {m.get('load_avg_after', float('nan')):.2f} after",
        "packages: " + ", ".join(f"{k} {pk.get(k)}" for k in ("cvxpy", "ecos", "clarabel", "osqp", "daqp", "numpy", "scipy")),
        "per-step times in ms over the steps after the first ('first' = mean first step); min..max, cpu = the "
        "latency (around act: measurement to input; cpu = the thread's CPU time, not inflated by other processes); "
        "update = the online learning around observe before each act, cycle = update + latency (what must fit "
        "in dt when the loop learns before it acts); rebuild = the same problems constructed anew from numpy data "
        "and solved each step",
        "",
        format_table(df),
        "",
        "goals:",
    ]
    for goal, ok, detail in check_goals(df):
        lines.append(f"  [{'met' if ok else 'NOT met'}] {goal}: {detail}")
    return "\n".join(lines)


def cmd_bench(args) -> int:
    import sys

    from .config import ConfigError
    from .io import write_csv_atomic, write_text_atomic

    try:
        df, steps = run_bench(args.config or "duffing_paper", seeds=args.seeds, steps=args.steps,
                              controllers=args.controllers, baseline=not args.no_baseline,
                              progress=not args.no_progress, return_steps=True)
    except ConfigError as exc:
        print(f"rkmpc-bench: config error: {exc}", file=sys.stderr)
        return 2
    if args.steps_output:  # the tables first: a failure while formatting must not lose a long run
        write_csv_atomic(steps, Path(args.steps_output))
    if args.output:
        out = Path(args.output)
        write_csv_atomic(df, out)
        write_text_atomic(out.with_suffix(".machine.json"), json.dumps(df.attrs["machine"], indent=2, default=str) + "\n")
    report = format_report(df)
    print(report)
    if args.output:
        write_text_atomic(out.with_suffix(".txt"), report + "\n")
        print(f"\nwritten: {out} (+ {out.with_suffix('.machine.json').name}, {out.with_suffix('.txt').name})")
    return 0


def add_cli(subparsers) -> None:
    """Add ``bench [CONFIG] [--seeds N] [--output FILE.csv] ...`` to the ``rkmpc-bench`` parser."""
    p = subparsers.add_parser("bench", help="per-step compute time of every controller vs a rebuild-each-step baseline")
    p.add_argument("config", nargs="?", help="a YAML file or a shipped config name (default: duffing_paper)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..SEEDS-1 (default 3)")
    p.add_argument("--steps", type=int, help="steps per episode (default: the config's)")
    p.add_argument("--controllers", nargs="+", help="only the controllers with these labels or names (a name keeps all its labels)")
    p.add_argument("--output", "-o", help="write the summary table to this CSV file")
    p.add_argument("--steps-output", help="also write the per-step table to this CSV file")
    p.add_argument("--no-baseline", action="store_true", help="skip the rebuild-each-step baseline")
    p.add_argument("--no-progress", action="store_true", help="no per-episode progress lines")
    p.set_defaults(func=cmd_bench)


if __name__ == "__main__":  # python -m rkmpc_bench.bench [CONFIG] ...
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m rkmpc_bench.bench")
    add_cli(parser.add_subparsers(dest="command"))
    sys.exit(cmd_bench(parser.parse_args(["bench", *sys.argv[1:]])))
