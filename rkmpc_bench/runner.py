"""Run experiments: collect data, fit controllers, close the loop, write the tables.

For every scenario and every seed the runner collects one training dataset
through the env API (:func:`rkmpc_bench.data.collect`, seeded by the seed) and
hands the *same* dataset to every controller, so controllers are compared on
equal data. Each (scenario, seed, controller) is one episode
(:func:`run_episode`). Failures are data: an exception inside ``fit`` or an
episode is recorded in ``episodes.csv`` (column ``error``) and the run goes on.

The files of a results folder (the tables' schema is documented in the
README): four tables, ``steps.csv``, ``episodes.csv``, ``summary.csv`` and
``plans.csv``, with ``task.json``, ``config.yaml`` and ``versions.json`` beside
them; ``scenarios.csv`` and ``certificates.json`` when the scenarios are
certified, ``report.md`` and ``figures/`` when a report is asked for.

* ``steps.csv``: one row per time ``t = 0..T`` of every episode: the state
  ``x_t`` (columns named after the task's state names), the action ``u_t``
  applied at ``t`` (empty in the last row), ``violation`` = ``max(P x_t - q)``,
  the step's latency ``wall_time_s`` (wall clock around ``act``; ``cpu_time_s``
  the thread's CPU time of the same call), ``update_time_s`` (around the
  ``observe`` of the transition into ``x_t`` that preceded it, plus any update
  done inside ``act``), ``solver_time_s``,
  ``status``, ``fallback`` (bool), ``fallback_kind`` (the layer or fallback that acted) and
  ``certified`` (the controller's robust layer with a calibrated tube chose the action;
  ``StepStats.extra["certified"]``);
* ``episodes.csv``: one row per episode (see :mod:`rkmpc_bench.metrics`);
  ``error`` holds what a failed episode raised and ``warnings`` the
  :class:`~rkmpc_bench.config.ConfigWarning` caveats of the episode (a target
  outside the constraints, a lifting the data cannot determine);
* ``summary.csv``: one row per env x controller x scenario over seeds;
* ``plans.csv``: at the steps ``plan_steps`` of the config, the planned state
  trajectory (``k = 0..T``) and the back-off ``backoff_<i>`` of every state
  constraint ``i`` (row ``i`` of ``P``), for the tube figure of the report;
* ``task.json``: every scenario's declared task (``P, q, H, g``, target,
  ``dt``, names, units, uncertainty; :mod:`rkmpc_bench.taskfile`), so the
  folder can be read without the env;
* ``config.yaml``: the resolved config, with what the run was (``run``:
  kind, partial, episodes); ``versions.json``: Python, platform, CPU and the
  package versions (:func:`rkmpc_bench.io.write_metadata`);
* ``scenarios.csv`` and ``certificates.json``: the scenario certificates
  under the true model (:func:`rkmpc_bench.certify.write_scenarios`).
"""
from __future__ import annotations

import contextlib
import shutil
import time
import traceback
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .controllers.base import timed_act, timed_observe
from .config import ConfigWarning, Experiment, Scenario, make_env, validate_experiment
from .data import collect
from .io import source_revision, write_csv_atomic, write_metadata
from .outdir import Interrupted, StagedFolder, interrupt_signal
from .taskfile import experiment_record, write_task_file
from .metrics import apply_certificates, episode_metrics, summarize, tracking_cost
from .true_model import true_model_of
from .tube_check import check_plan, claims_tube

__all__ = ["run_episode", "run_job", "run_experiment", "make_env", "ExperimentResult", "EPISODE_COLUMNS"]


@dataclass
class ExperimentResult:
    """The tables of a run, the folder they were written to and what the run was (``config.yaml``'s ``run``)."""

    steps: pd.DataFrame
    episodes: pd.DataFrame
    summary: pd.DataFrame
    plans: pd.DataFrame
    output_dir: Path | None
    run: dict = field(default_factory=dict)  # kind, partial, episodes, episodes_planned (, interrupted_by)
    report: Path | None = None  # report.md, when the run wrote one


def run_episode(env, controller, scenario: Scenario, seed: int, n_steps: int,
                plan_steps=(), tube_check_every: int = 1, on_step=None) -> tuple[list[dict], dict, list[dict]]:
    """Close the loop for ``n_steps`` steps; return the step rows, end-of-episode info and plan rows.

    Each step is real-time MPC's cycle: ``controller.act(x_t)`` timed
    (``wall_time_s``, the latency), ``env.step``, then
    ``controller.observe(x_{t+1})`` timed (the update: online learning from
    the transition just made, before the next ``act``); the step row of
    ``t + 1`` gets that update's time as ``update_time_s`` (plus any update
    ``act`` did itself, ``StepStats.update_time_s``). ``on_step(t, row,
    stats)``, when given, is called after each ``env.step`` with the step's
    row and :class:`~rkmpc_bench.controllers.base.StepStats` (outside the
    timed calls; ``rkmpc-bench bench`` records its per-step figures there).

    At every ``t`` in ``plan_steps`` the controller's planned trajectory and
    back-offs (``StepStats.planned_states`` / ``backoffs``), if it reports them,
    become rows ``t, k, <state names>, backoff_<i>`` of ``plans.csv``; with a
    true model and planned inputs they also get ``true_<state name>``, the
    true model's open-loop roll of the plan's inputs from the true state.

    Tube validity (:mod:`rkmpc_bench.tube_check`): every ``tube_check_every``
    steps (0: never), when the env has a true model
    (:func:`rkmpc_bench.true_model.true_model_of`) and the step's plan claims
    a tube (some positive back-off) and reports its inputs, the plan is
    rolled out open loop on the true model and checked row by row at every
    ``k``; the step row gets ``tube_checked``, ``tube_valid`` (the tube held
    at every ``k``), ``tube_k_checked`` / ``tube_k_inside`` (counts of
    ``k``) and ``tube_worst_ratio`` (largest true deviation over back-off).
    This work is outside the timed ``act`` call.

    The env is reset with the scenario's initial state and target; the
    controller gets the first observation and the env's declared task.
    Raises whatever the controller or env raises (the caller records it);
    the rows recorded so far are attached to the exception as ``.rows``.
    """
    obs, info = env.reset(seed=int(seed), options=scenario.reset_options())
    task = env.get_wrapper_attr("task")
    _warn_if_target_unsafe(task, scenario)
    model = true_model_of(env) if tube_check_every else None
    controller.reset(np.asarray(obs, dtype=float), task)
    rows: list[dict] = []
    plans: list[dict] = []
    plan_steps = set(plan_steps)
    end = {"terminated": False, "termination_reason": ""}
    x = np.asarray(obs, dtype=float)
    update = 0.0   # no transition precedes the first step
    try:
        for t in range(n_steps):
            u, stats, wall, cpu = timed_act(controller, x)
            u = np.asarray(u, dtype=float).reshape(task.m)
            row = _row(t, x, u, task, info, wall, stats, update, cpu)
            x_true = np.asarray(info.get("state", x), dtype=float)
            check = None
            if (model is not None and t % tube_check_every == 0 and stats.planned_inputs is not None
                    and stats.planned_states is not None and claims_tube(stats.backoffs)):
                check = check_plan(model, task.P, x_true, stats.planned_states, stats.planned_inputs,
                                   stats.backoffs, t)
                row.update(tube_checked=True, tube_valid=check.valid, tube_k_checked=int(check.inside.size),
                           tube_k_inside=int(check.inside.sum()), tube_worst_ratio=check.worst_ratio)
            rows.append(row)
            if t in plan_steps and stats.planned_states is not None:
                roll = None
                if check is not None:
                    roll = check.true_states
                elif model is not None and stats.planned_inputs is not None:
                    roll = model.rollout(x_true, stats.planned_inputs, t)
                plans.extend(_plan_rows(t, stats, task, roll))
            obs, _, terminated, truncated, info = env.step(u.astype(env.action_space.dtype))
            x = np.asarray(obs, dtype=float)
            if on_step is not None:
                on_step(t, row, stats)
            if terminated:
                end = {"terminated": True, "termination_reason": str(info.get("termination_reason", ""))}
                break
            if truncated:
                break
            if t + 1 < n_steps:   # the update from the transition just made, before the next act
                update = timed_observe(controller, x)
        rows.append(_row(len(rows), x, np.full(task.m, np.nan), task, info, np.nan, None))
    except Exception as exc:
        exc.rows = rows
        raise
    return rows, end, plans


def _warn_if_target_unsafe(task, scenario: Scenario) -> None:
    """A :class:`ConfigWarning` when the episode's target lies outside the state constraints.

    Not an error: such a target is a legitimate stress case (a controller
    should stop at the bound, and the certificates say what is achievable),
    but reaching it means violating the constraints, so the episode records it.
    """
    excess = task.constraint_violation(np.asarray(task.target, dtype=float))
    if excess > 0:
        warnings.warn(f"scenario {scenario.name}: target {np.asarray(task.target, dtype=float).tolist()} is outside "
                      f"the state constraints (max(P target - q) = {excess:.4g} > 0); reaching it violates them",
                      ConfigWarning, stacklevel=2)


def _warn_if_underdetermined(controller) -> None:
    """A :class:`ConfigWarning` when the controller's fitted Koopman model (its ``model_``) has fewer
    transitions than regressors: a lifting larger than the data can determine."""
    model = getattr(controller, "model_", None)
    if getattr(model, "underdetermined_", False):
        lift = model.lifting_
        warnings.warn(f"lifting d_x={lift.d_x}, d_u={lift.d_u}: {lift.N + lift.m} regressors (N + m) but "
                      f"{model.n_samples_} training transitions; the data cannot determine the model",
                      ConfigWarning, stacklevel=2)


def _plan_rows(t, stats, task, roll=None) -> list[dict]:
    out = []
    for k, xk in enumerate(np.asarray(stats.planned_states)):
        row = {"t": t, "k": k}
        row.update({name: float(v) for name, v in zip(task.state_names, xk)})
        if stats.backoffs is not None and k < len(stats.backoffs):   # a plan may claim a tube for k <= K only
            row.update({f"backoff_{i}": float(b) for i, b in enumerate(stats.backoffs[k])})
        if roll is not None and k < len(roll):
            row.update({f"true_{name}": float(v) for name, v in zip(task.state_names, roll[k])})
        out.append(row)
    return out


def _row(t, x, u, task, info, wall, stats, update: float = 0.0, cpu: float = float("nan")) -> dict:
    """One step row; scored on the true state (``info["state"]``) when the env gives it.

    Under measurement noise the controller sees ``x`` (the observation) while
    safety and tracking are judged on the true state; the observation then
    goes into ``obs_<name>`` columns.
    """
    row = {"t": t}
    x_true = np.asarray(info.get("state", x), dtype=float)
    row.update({name: float(v) for name, v in zip(task.state_names, x_true)})
    if "measurement_noise" in (getattr(task, "uncertainty", None) or {}):
        row.update({f"obs_{name}": float(v) for name, v in zip(task.state_names, x)})
    row.update({name: float(v) for name, v in zip(task.input_names, u)})
    row["violation"] = task.constraint_violation(x_true)
    row["tracking_error"] = float(np.linalg.norm(x_true - task.target))
    row["action_clipped"] = bool(info.get("action_clipped", False)) if stats is not None else False
    row["wall_time_s"] = wall
    row["cpu_time_s"] = cpu
    if stats is None:
        row.update(solver_time_s=np.nan, update_time_s=np.nan, status="", objective=np.nan, fallback=False,
                   fallback_kind="", certified=False)
    else:
        row.update(solver_time_s=stats.solver_time_s, update_time_s=update + stats.update_time_s, status=stats.status,
                   objective=stats.objective,
                   fallback=bool(stats.fallback), fallback_kind=stats.fallback,
                   certified=bool(stats.extra.get("certified", False)) if stats.extra else False)
    return row


def make_controller_for(spec, env, env_id: str = ""):
    """The controller of ``spec`` for ``env``; a privileged one (an oracle) is handed the env's true model.

    Oracles are the only controllers that see the true model
    (:func:`rkmpc_bench.true_model.true_model_of`); an env that declares none
    makes a privileged controller an error.
    """
    controller = spec.make()
    if getattr(controller, "privileged", False):
        model = true_model_of(env)
        if model is None:
            raise RuntimeError(f"{spec.label} is privileged and needs the env's true model; "
                               f"{env_id or 'the env'} declares none (TaskWrapper(..., true_model=...))")
        controller.set_true_model(model)
    return controller


def run_experiment(exp: Experiment, output_dir: str | Path | None = None, progress: bool = True,
                   write: bool = True, certify: bool = True, overwrite: bool = False,
                   report: bool = False) -> ExperimentResult:
    """Run every (scenario, seed, controller) of ``exp``; write the tables if ``write``.

    Validates the whole experiment first (:func:`validate_experiment`), so a
    bad config fails before any work. With ``write``, the output folder is
    then checked and locked before any work, and one that already holds
    results is refused unless ``overwrite``
    (:class:`rkmpc_bench.outdir.StagedFolder`, an
    :class:`~rkmpc_bench.outdir.OutputError`); every scenario's declared task
    is read from its env (``task.json``, :mod:`rkmpc_bench.taskfile`); the tables, and with
    ``report`` the report and its figures (:func:`rkmpc_bench.report.write_report`),
    are written into a staging folder that replaces the old one as a whole.

    With ``certify`` (the default), every scenario is also certified under
    the env's true model (:func:`rkmpc_bench.certify.certify_experiment`,
    cached): ``scenarios.csv`` holds the least achievable worst violation
    ``v*`` and the oracle cost, and the episodes and the summary gain
    ``excess_violation`` and ``cost_regret``
    (:func:`rkmpc_bench.metrics.apply_certificates`). A certification that
    fails is recorded in ``scenarios.csv`` (its status), never fatal.

    An interrupt (``KeyboardInterrupt``, or SIGINT / SIGTERM raised as
    :class:`~rkmpc_bench.outdir.Interrupted`) keeps the finished episodes: they
    are written as a partial run (``run: {partial: true, episodes, episodes_planned,
    interrupted_by}`` in ``config.yaml``; no certificates), and then
    :class:`~rkmpc_bench.outdir.Interrupted` is raised saying so. Interrupted
    before any episode finished, nothing is written.
    """
    validate_experiment(exp)
    source_revision()   # the code that runs, read now (versions.json is written at the end)
    out = Path(output_dir) if output_dir is not None else exp.output_dir()
    with contextlib.ExitStack() as stack:
        stage = stack.enter_context(StagedFolder(out, overwrite=overwrite)) if write else None
        tasks = experiment_record(exp.to_dict()) if write else None   # before any episode: a failure costs nothing
        result, scenarios_df, stop = _run_all(exp, progress, certify)
        done, planned = result.run["episodes"], result.run["episodes_planned"]
        if stop is not None and (not done or not write):
            kept = f"{out} was left as it was" if write else "nothing was written"
            raise Interrupted.of(stop, f"interrupted by {interrupt_signal(stop)} after {done} of {planned} "
                                       f"episodes; {kept}")
        if not write:
            return result
        result.output_dir = out
        report_cut, stop = _write_run(stage.path, exp, result, scenarios_df, tasks, report, stop)
        stage.commit()
    if stop is not None:
        what = (f"the {done} finished episodes of {planned} were written to {out} as a partial run "
                "(run.partial: true in config.yaml)") if result.run["partial"] else f"the tables were written to {out}"
        if report_cut:
            what += f"; the report was not written (rkmpc-bench report {out})"
        raise Interrupted.of(stop, f"interrupted by {interrupt_signal(stop)}: {what}")
    return result


def _run_all(exp: Experiment, progress: bool, certify: bool):
    """Every episode and the tables: ``(result without output_dir, scenarios table or None, interrupt or None)``.

    An interrupt while episodes run keeps those finished (a partial run); one
    during the certification keeps them all, without certificates.
    """
    step_frames, episode_rows, plan_frames, stop = _collect(exp, progress)
    steps_df = pd.concat(step_frames, ignore_index=True) if step_frames else pd.DataFrame()
    episodes_df = _ordered(pd.DataFrame(episode_rows), EPISODE_COLUMNS)
    scenarios_df = None
    if certify and stop is None and episode_rows:
        try:
            scenarios_df = certify_scenarios(exp, progress=progress)
        except KeyboardInterrupt as exc:
            stop = exc
    if scenarios_df is not None:
        episodes_df = apply_certificates(episodes_df, scenarios_df)
    plans_df = pd.concat(plan_frames, ignore_index=True) if plan_frames else pd.DataFrame()
    run = {"kind": "run", "partial": stop is not None, "episodes": len(episode_rows),
           "episodes_planned": len(exp.scenarios) * len(exp.seeds) * len(exp.controllers)}
    if stop is not None:
        run["interrupted_by"] = interrupt_signal(stop)
    return ExperimentResult(steps_df, episodes_df, summarize(episodes_df), plans_df, None, run), scenarios_df, stop


def _write_run(folder: Path, exp: Experiment, result: ExperimentResult, scenarios_df, tasks: dict, report: bool,
               stop):
    """The run's files in ``folder`` (``tasks``: the ``task.json`` record); with ``report`` the report too, unless
    an interrupt cuts it short (then it is left out and the tables stay). Returns ``(report cut short, interrupt
    or None)``."""
    write_metadata(folder, {**exp.to_dict(), "run": result.run})
    write_task_file(folder, tasks)
    for name in ("steps", "episodes", "summary", "plans"):
        write_csv_atomic(getattr(result, name), folder / f"{name}.csv")
    if scenarios_df is not None:
        from .certify import write_scenarios

        write_scenarios(scenarios_df, folder)
    if not report:
        return False, stop
    from .report import write_report

    try:
        write_report(folder)
    except KeyboardInterrupt as exc:
        (folder / "report.md").unlink(missing_ok=True)
        shutil.rmtree(folder / "figures", ignore_errors=True)
        return True, stop if stop is not None else exc
    result.report = result.output_dir / "report.md"
    return False, stop


def _collect(exp: Experiment, progress: bool):
    """Every job of ``exp`` in config order: ``(step frames, episode rows, plan frames, interrupt or None)``.

    An interrupt stops the loop; the episodes finished until then (those of
    the job in flight included) are returned with it.
    """
    from tqdm.auto import tqdm

    envs = {}  # one env per distinct set of env kwargs (scenarios may override some)
    step_frames, episode_rows, plan_frames = [], [], []
    jobs = [(sc, seed) for sc in exp.scenarios for seed in exp.seeds]
    bar = tqdm(total=len(jobs) * len(exp.controllers), disable=not progress, desc=exp.name, unit="episode")
    stop = None
    try:
        for sc, seed in jobs:
            key = repr(sorted(sc.env_kwargs.items()))
            if key not in envs:
                envs[key] = make_env(exp, sc)
            done = run_job(exp, sc, seed, env=envs[key], on_episode=lambda: bar.update(1))
            for sink, part in zip((step_frames, episode_rows, plan_frames), done):
                sink.extend(part)
    except KeyboardInterrupt as exc:
        for sink, part in zip((step_frames, episode_rows, plan_frames), getattr(exc, "finished", ((), (), ()))):
            sink.extend(part)
        stop = exc
    finally:
        bar.close()
        for env in envs.values():
            env.close()
    return step_frames, episode_rows, plan_frames, stop


def certify_scenarios(exp: Experiment, progress: bool = False) -> pd.DataFrame:
    """:func:`rkmpc_bench.certify.certify_experiment`, with a failure turned into a recorded row per scenario."""
    try:
        from .certify import certify_experiment

        return certify_experiment(exp, progress=progress)
    except Exception as exc:  # recorded, not fatal: the run's own tables do not depend on it
        msg = f"{type(exc).__name__}: {exc}"
        return pd.DataFrame([{"env": exp.env.id, "scenario": sc.name, "min_violation": np.nan,
                              "oracle_cost": np.nan, "status_violation": msg} for sc in exp.scenarios])


#: The documented leading columns of ``episodes.csv`` (more may follow).
EPISODE_COLUMNS = (
    "run_id", "env", "controller", "privileged", "scenario", "seed", "steps", "max_violation", "violating_steps",
    "violation_rate", "min_margin", "final_error", "rms_error", "reached_target", "wall_time_min_s",
    "wall_time_mean_s", "wall_time_p95_s", "wall_time_max_s", "solver_time_mean_s", "solver_time_max_s",
    "infeasible_steps", "fallback_steps", "L_eps", "A_norm", "terminal_feasible", "n_train", "near_bound_steps",
    "near_bound_time_s", "certified_rate", "violations_certified", "violations_uncertified", "tracking_cost",
    "tube_checked_plans", "tube_valid_rate", "tube_valid_plans",
    "tube_worst_ratio", "uncertainty", "error", "warnings",
)


def _ordered(df: pd.DataFrame, leading) -> pd.DataFrame:
    cols = list(leading) + [c for c in df.columns if c not in leading]
    return df.reindex(columns=cols)


def run_job(exp: Experiment, sc: Scenario, seed: int, env=None, on_episode=None
            ) -> tuple[list[pd.DataFrame], list[dict], list[pd.DataFrame]]:
    """One job: collect the seed's dataset for scenario ``sc``, then one episode per controller.

    Returns the step tables (one DataFrame per episode), the episode rows and
    the plan tables.
    Every failure is recorded in the rows, never raised; an interrupt
    (``KeyboardInterrupt``) is, with the finished episodes attached as
    ``.finished`` (the three lists). ``env`` may be passed
    to reuse one env instance across jobs.
    """
    own_env = env is None
    env = make_env(exp, sc) if own_env else env
    step_frames, episode_rows, plan_frames = [], [], []
    try:
        data_error = ""
        try:
            dataset = collect(env, exp.data.trajectories, exp.data.steps, seed, policy=exp.data.make_policy(env),
                              reset_options=sc.reset_options(), action_scale=exp.data.action_scale)
        except Exception as exc:  # recorded, not fatal
            dataset, data_error = None, f"data collection: {type(exc).__name__}: {exc}"
        for spec in exp.controllers:
            base = {"run_id": f"{sc.name}/{spec.label}/seed{seed}", "env": exp.env.id,
                    "controller": spec.label, "scenario": sc.name, "seed": seed}
            steps, ep, plans = _run_one(env, spec, dataset, data_error, sc, seed, exp)
            for frame, sink in ((steps, step_frames), (plans, plan_frames)):
                if len(frame):
                    for k, v in reversed(base.items()):
                        frame.insert(0, k, v)
                    sink.append(frame)
            episode_rows.append({**base, **ep})
            if on_episode is not None:
                on_episode()
    except KeyboardInterrupt as exc:   # the episodes finished before it go with it
        exc.finished = (step_frames, episode_rows, plan_frames)
        raise
    finally:
        if own_env:
            env.close()
    return step_frames, episode_rows, plan_frames


_RUN_INFO_DEFAULTS = {"L_eps": np.nan, "A_norm": np.nan, "terminal_feasible": None}


def _episode_cost(steps: pd.DataFrame, task, env, exp: Experiment) -> float:
    """The benchmark's tracking cost ``J`` of an episode (:func:`rkmpc_bench.metrics.tracking_cost`).

    On the true states of the rows and the actions the env applied (clipped
    to its action box); NaN for an episode that ended before its first step.
    """
    if len(steps) < 2:
        return float("nan")
    X = steps[list(task.state_names)].to_numpy(float)
    U = steps[list(task.input_names)].to_numpy(float)[:-1]
    space = env.action_space
    U = np.clip(U, space.low, space.high)
    Q, R = exp.cost.matrices(task)
    return tracking_cost(X, U, task.target, Q, R)


def _run_one(env, spec, dataset, data_error, sc, seed, exp):
    """One episode, with every failure turned into a recorded error."""
    error, rows, plans, info, fit_time = data_error, [], [], {}, np.nan
    dt = float(env.get_wrapper_attr("task").dt)
    end = {"terminated": False, "termination_reason": ""}
    privileged = False
    recorder = _RecordedWarnings()
    if not error:
        with recorder:
            try:
                controller = make_controller_for(spec, env, exp.env.id)
                privileged = bool(getattr(controller, "privileged", False))
                t0 = time.perf_counter()
                controller.fit(dataset)
                fit_time = time.perf_counter() - t0
                _warn_if_underdetermined(controller)
                info = dict(controller.run_info())
                rows, end, plans = run_episode(env, controller, sc, seed, exp.episode_steps, exp.plan_steps,
                                               exp.tube_check_every)
                info = dict(controller.run_info())  # some diagnostics are updated online
            except Exception as exc:  # recorded, the run goes on
                rows = getattr(exc, "rows", rows)
                tb = traceback.extract_tb(exc.__traceback__)[-1]
                error = f"{type(exc).__name__}: {exc} ({Path(tb.filename).name}:{tb.lineno})"
    steps = pd.DataFrame(rows)
    task = env.get_wrapper_attr("task")
    ep = {**_RUN_INFO_DEFAULTS, "n_train": dataset.n_transitions if dataset is not None else 0}
    ep["privileged"] = privileged
    if len(steps):
        ep.update(episode_metrics(steps, exp.violation_tol, exp.reach_tol, exp.margin_tol, dt, exp.deadline_fraction))
        ep["tracking_cost"] = _episode_cost(steps, task, env, exp)
    ep.update(info)
    ep.update(end)
    ep["fit_time_s"] = fit_time
    unc = getattr(task, "uncertainty", None) or {}
    ep["uncertainty"] = ",".join(sorted(unc)) if unc else "none"
    ep["error"] = error
    ep["warnings"] = "; ".join(recorder.messages)
    return steps, ep, pd.DataFrame(plans)


class _RecordedWarnings(warnings.catch_warnings):
    """Collects the :class:`ConfigWarning` messages raised inside (each distinct one once, in order) for the
    episode's ``warnings`` column; any other warning is passed on as if it had not been caught."""

    def __init__(self):
        super().__init__(record=True)
        self.messages: list[str] = []

    def __enter__(self):
        self._caught = super().__enter__()
        warnings.simplefilter("always", ConfigWarning)
        return self

    def __exit__(self, *exc):
        super().__exit__(*exc)
        for w in self._caught:
            if issubclass(w.category, ConfigWarning):
                if str(w.message) not in self.messages:
                    self.messages.append(str(w.message))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
        return False
