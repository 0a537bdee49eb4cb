"""Parameter sweeps: many experiment points x seeds x scenarios, resumable, serial or in parallel.

A sweep config is an ordinary experiment config plus an optional top-level
``sweep:`` mapping whose ``grid`` lists values for paths into the raw config;
the sweep runs the cartesian product of those values::

    sweep:
      grid:
        controllers.nominal-kmpc.params.ridge: [0.0, 0.01]   # a controller by label or name
        controllers[*].params.horizon: [10, 15]               # every controller
        data.trajectories: [5, 10]
        env.kwargs.d: [-0.5, -0.3]

Paths are dotted keys into the raw mapping; list items are chosen by
``[index]``, ``[*]`` (all items) or by their ``label`` (else ``name``), either
as ``controllers.<label>`` or ``controllers[<label>]``. Missing mappings on the
way (``env.kwargs``, ``controllers.x.params``) are created. Every point is parsed
and validated (:func:`~rkmpc_bench.config.validate_experiment`) before any work;
a bad path or value is a :class:`~rkmpc_bench.config.ConfigError` naming
``sweep.grid.<path>``.

**Jobs.** One job is one point x one scenario x one seed: an
:class:`~rkmpc_bench.config.Experiment` with that single scenario and seed, run
by :func:`~rkmpc_bench.runner.run_job` (all controllers of the point, on the same
dataset). A job's id hashes what determines its result (the point's resolved
config without ``name``/``output``/``seeds``/``scenarios``, the scenario, the seed,
the shard format and the package version), so ids are stable across runs and
across grids: growing the seed range reuses the shards already computed.

**Shards.** Each finished job is written as ``<output>/shards/<job_id>.pkl``
(a pickle of its step table, episode rows and plan table) through a temporary
file and ``os.replace``. A rerun skips every job whose shard exists (``force``
recomputes), so killing a sweep loses only the jobs in flight. Every shard also
records a fingerprint of the package sources that computed it
(:func:`code_fingerprint`); merging warns about shards from other code, since
a code change does not change the job ids. A job that raises
becomes episode rows with ``error`` set and the sweep goes on; a job whose
worker died (a crashed process, a lost Dask worker) is recorded the same way in
``<job_id>.lost.pkl`` and retried by the next run.

**Tables.** After the last job the shards are merged in a fixed order (point,
then scenario and seed in config order, then controller in config order), so
the tables do not depend on which executor ran the jobs, in which order they
finished, or how many runs it took. ``steps.csv`` and ``plans.csv`` are streamed
shard by shard into a temporary file that is renamed at the end: the coordinator
never holds more than one job's step rows. Every table starts with ``point_id``
and one column per grid path (named by the path). ``summary.csv`` has one row per
point x env x controller x scenario: the columns of
:func:`~rkmpc_bench.metrics.summarize` (Wilson intervals of the violating-run and
reached-target rates) plus ``n_seeds`` and, for each metric of
:data:`CI_METRICS`, ``<metric>_mean`` and ``<metric>_ci95`` (half-width of the
95% Student-t interval of the mean over the successful seeds). ``task.json``
(:mod:`rkmpc_bench.taskfile`) holds every point's scenario tasks, read from
their envs when the shards are merged.

**Executors.** ``workers=1`` runs jobs in this process (for debugging),
``workers=N`` in a local process pool (``forkserver``, else ``spawn``), and
``scheduler=ADDRESS`` on a running Dask distributed cluster (the optional
``dask`` extra). Workers run single-threaded BLAS (``OMP/OPENBLAS/MKL_NUM_THREADS=1``).

What a sweep *is* (the grid, its points, their validation: :func:`expand_sweep`,
:func:`load_sweep`, :func:`set_path`) lives in :mod:`rkmpc_bench.sweep_spec`
and is re-exported here; this module runs one.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import functools
import hashlib
import json
import math
import multiprocessing
import os
import pickle
import sys
import time
import traceback
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np
import pandas as pd
import yaml

from .config import Experiment, Scenario
from .io import source_revision, temp_sibling, write_bytes_atomic, write_csv_atomic, write_metadata
from .outdir import Interrupted, StagedFolder, folder_entries, interrupt_signal
from .metrics import TIMING_COLUMNS, apply_certificates, summarize
from .runner import EPISODE_COLUMNS, run_job
from .taskfile import sweep_record, write_task_file
from .sweep_spec import Sweep, SweepPoint, canonical_json, expand_sweep, load_sweep, set_path

__all__ = [
    "CI_METRICS",
    "SHARD_FORMAT",
    "THREAD_ENV",
    "Job",
    "Sweep",
    "SweepPoint",
    "SweepResult",
    "DaskExecutor",
    "JobExecutor",
    "ProcessExecutor",
    "SerialExecutor",
    "add_cli",
    "expand_sweep",
    "is_timing_column",
    "load_sweep",
    "code_fingerprint",
    "make_executor",
    "plan_jobs",
    "run_sweep",
    "set_path",
    "summarize_sweep",
]

#: Version of the shard layout; part of every job id, so a change invalidates old shards.
SHARD_FORMAT = 1

#: Environment every worker gets: single-threaded BLAS/OpenMP (the jobs are the parallelism).
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: Episode metrics whose mean over seeds gets a 95% t-interval in ``summary.csv``.
CI_METRICS = (
    "final_error", "rms_error", "max_violation", "min_margin", "violation_rate", "violating_steps",
    "steps", "infeasible_steps", "fallback_steps", "wall_time_mean_s", "solver_time_mean_s", "fit_time_s",
)

# -------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class Job:
    """One point x scenario x seed, by index into the sweep (light: the coordinator holds all of them)."""

    job_id: str
    point: int
    scenario: int
    seed: int


@dataclass(frozen=True)
class _Task:
    """What a worker needs to run one job."""

    job_id: str
    experiment: Experiment  # with the single scenario and seed of the job


def _point_key(exp: Experiment) -> str:
    d = exp.to_dict()
    for key in ("name", "output", "seeds", "scenarios", "description"):   # prose does not change a result
        d.pop(key, None)
    return canonical_json(d)


def _job_id(point_key: str, scenario: Scenario, seed: int) -> str:
    from . import __version__

    blob = canonical_json({"point": json.loads(point_key), "scenario": asdict(scenario), "seed": int(seed),
                            "format": SHARD_FORMAT, "version": __version__})
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def plan_jobs(sweep: Sweep) -> list[Job]:
    """Every job of the sweep, in table order: point, scenario, seed (config order)."""
    jobs = []
    for p, point in enumerate(sweep.points):
        key = _point_key(point.experiment)
        for s, sc in enumerate(point.experiment.scenarios):
            for seed in point.experiment.seeds:
                jobs.append(Job(_job_id(key, sc, seed), p, s, int(seed)))
    return jobs


def _task(sweep: Sweep, job: Job) -> _Task:
    exp = sweep.points[job.point].experiment
    sc = exp.scenarios[job.scenario]
    return _Task(job.job_id, replace(exp, scenarios=(sc,), seeds=(job.seed,), output=None))


def _error_rows(exp: Experiment, message: str) -> list[dict]:
    sc, seed = exp.scenarios[0], exp.seeds[0]
    return [{"run_id": f"{sc.name}/{spec.label}/seed{seed}", "env": exp.env.id, "controller": spec.label,
             "scenario": sc.name, "seed": seed, "error": message} for spec in exp.controllers]


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """Hash of the package's Python sources (suite, controllers, envs), as this process sees them.

    Job ids hash the parameters only, so that a rerun finds its shards; each
    shard also records the code that computed it, and merging warns when
    shards come from code other than the current one.
    """
    import rkmpc_bench
    from rkmpc_bench import controllers, envs

    h = hashlib.sha256()
    for pkg in (rkmpc_bench, controllers, envs):
        root = Path(pkg.__file__).parent
        for f in sorted(root.rglob("*.py")):
            h.update(f"{pkg.__name__}/{f.relative_to(root).as_posix()}\0".encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _limit_threads() -> None:
    os.environ.update(THREAD_ENV)


def _execute(task: _Task) -> tuple[dict, bytes]:
    """The job function every executor runs: run the job, return (counts, pickled shard).

    Thread limits are the executor's business (pool initializer, Dask nanny),
    not this function's: in process (``--workers 1``) it leaves the caller's
    environment alone.
    """
    exp = task.experiment
    t0, c0 = time.perf_counter(), time.process_time()
    status, error = "ok", ""
    try:
        step_frames, episodes, plan_frames = run_job(exp, exp.scenarios[0], exp.seeds[0])
    except Exception as exc:  # recorded, the sweep goes on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        error = f"job: {type(exc).__name__}: {exc}{where}"
        status, step_frames, plan_frames, episodes = "error", [], [], _error_rows(exp, error)
    shard = {
        "format": SHARD_FORMAT,
        "job_id": task.job_id,
        "status": status,
        "error": error,
        "elapsed_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "code": code_fingerprint(),
        "steps": pd.concat(step_frames, ignore_index=True) if step_frames else pd.DataFrame(),
        "episodes": episodes,
        "plans": pd.concat(plan_frames, ignore_index=True) if plan_frames else pd.DataFrame(),
    }
    info = {"job_id": task.job_id, "status": status, "cpu_s": shard["cpu_s"],
            "failed_episodes": sum(1 for r in episodes if r.get("error"))}
    return info, pickle.dumps(shard, protocol=pickle.HIGHEST_PROTOCOL)


def _lost_shard(task: _Task, exc: BaseException) -> tuple[dict, bytes]:
    error = f"lost: {type(exc).__name__}: {exc}"
    episodes = _error_rows(task.experiment, error)
    shard = {"format": SHARD_FORMAT, "job_id": task.job_id, "status": "lost", "error": error, "elapsed_s": np.nan,
             "code": None, "steps": pd.DataFrame(), "episodes": episodes, "plans": pd.DataFrame()}
    info = {"job_id": task.job_id, "status": "lost", "cpu_s": 0.0, "failed_episodes": len(episodes)}
    return info, pickle.dumps(shard, protocol=pickle.HIGHEST_PROTOCOL)


# --------------------------------------------------------------- executors


class JobExecutor:
    """Runs a job function over tasks; yields ``(task, result, exception)`` as jobs finish.

    Exactly one of ``result`` and ``exception`` is ``None``. An exception here
    means the job could not be run or its worker died (the job function itself
    records its own errors). At most :attr:`window` jobs are in flight, so the
    coordinator holds few results and a kill loses few jobs.
    """

    window: int = 1

    def imap_unordered(self, fn: Callable, tasks: Iterable) -> Iterator[tuple[Any, Any, BaseException | None]]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class SerialExecutor(JobExecutor):
    """Jobs one after the other in this process (``--workers 1``; breakpoints work)."""

    def imap_unordered(self, fn, tasks):
        for task in tasks:
            try:
                result = fn(task)
            except Exception as exc:
                yield task, None, exc
            else:
                yield task, result, None


def _pool_initializer(env: dict, lifeline) -> None:
    """Set up a pool worker: the thread variables, SIGINT left to the coordinator, and a watcher thread.

    ``lifeline`` is the read end of a pipe whose only write end the
    coordinator holds and never writes to. The watcher thread waits on it and
    ends the worker at once (``os._exit``) when it closes: when the coordinator
    cancels the pool (a sweep interrupted or failing) or dies, however (even
    by SIGKILL, when the kernel closes it). A worker cannot tell this from its
    parent: that is the forkserver, which itself stays up while workers live.
    """
    import signal
    import threading

    os.environ.update(env)
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C reaches the whole group: the coordinator handles it

    def watch():
        try:
            lifeline.recv_bytes()
        except (EOFError, OSError):
            pass
        os._exit(1)

    threading.Thread(target=watch, name="rkmpc-lifeline", daemon=True).start()


def _ping() -> int:
    return os.getpid()


class ProcessExecutor(JobExecutor):
    """A local :class:`concurrent.futures.ProcessPoolExecutor` (``forkserver``, else ``spawn``).

    The BLAS thread variables are set in this process's environment while the
    pool lives, so every worker starts with them (they are read when numpy
    loads), and again by the pool initializer. Every new pool is checked with a
    trivial task first: workers that cannot start at all (e.g. a main script
    without ``if __name__ == "__main__":``) raise ``RuntimeError``. A worker that
    dies later breaks the pool (``BrokenProcessPool``): the jobs it took down
    are yielded with the error and a fresh pool runs the rest.

    No worker outlives the sweep: every worker watches a pipe that this
    process holds open (:func:`_pool_initializer`) and ends at once when it
    closes, on ``close(cancel=True)`` (after an error or an interrupt) or when
    this process dies, even by SIGKILL. The forkserver ends once this process
    and its workers have, and the resource tracker after them.
    """

    def __init__(self, workers: int | None = None, start_method: str | None = None):
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError(f"workers: expected a positive integer, got {workers!r}")
        methods = multiprocessing.get_all_start_methods()
        self.start_method = start_method or ("forkserver" if "forkserver" in methods else "spawn")
        self.window = 2 * self.workers
        self._saved_env = {k: os.environ.get(k) for k in THREAD_ENV}
        os.environ.update(THREAD_ENV)
        self._ctx = multiprocessing.get_context(self.start_method)
        if self.start_method == "forkserver":
            self._ctx.set_forkserver_preload(["rkmpc_bench.sweep", "rkmpc_bench.runner"])
        self._lifeline = ()   # (read end, write end) of the workers' lifeline pipe
        self._pool = None
        try:
            self._pool = self._new_pool()
        except BaseException:
            self.close(cancel=True)
            raise

    def _new_pool(self):
        reader, writer = self._lifeline = self._ctx.Pipe(duplex=False)
        pool = cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx,
                                      initializer=_pool_initializer, initargs=(dict(THREAD_ENV), reader))
        try:
            pool.submit(_ping).result(timeout=300)
        except Exception as exc:
            self._pool = pool
            self._shutdown(cancel=True)
            raise RuntimeError(
                f"worker processes ({self.start_method}) failed to start: {type(exc).__name__}: {exc}. "
                "A script that starts a sweep must guard it with `if __name__ == \"__main__\":`; "
                "--workers 1 runs in this process") from exc
        return pool

    def _restart(self):
        self._shutdown(cancel=True)   # a broken pool: what is left of it goes
        self._pool = self._new_pool()

    def imap_unordered(self, fn, tasks):
        tasks = iter(tasks)
        pending: dict = {}
        exhausted = False
        while True:
            broken = False
            while not exhausted and len(pending) < self.window:
                task = next(tasks, None)
                if task is None:
                    exhausted = True
                    break
                try:
                    pending[self._pool.submit(fn, task)] = task
                except cf.process.BrokenProcessPool as exc:  # broke since the last wait
                    yield task, None, exc
                    broken = True
                    break
            if pending:
                done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    task = pending.pop(fut)
                    exc = fut.exception()
                    broken |= isinstance(exc, cf.process.BrokenProcessPool)
                    yield (task, None, exc) if exc is not None else (task, fut.result(), None)
            if broken:  # every job still in the pool went down with it
                for fut, task in list(pending.items()):
                    try:
                        res = fut.result()
                    except BaseException as exc:  # noqa: BLE001 - reported, not raised
                        yield task, None, exc
                    else:
                        yield task, res, None
                pending.clear()
                if exhausted:
                    return
                self._restart()
            elif not pending and exhausted:
                return

    def _shutdown(self, cancel: bool) -> None:
        """Shut the pool down; with ``cancel`` the workers end at once, the jobs in flight with them."""
        if cancel:
            for end in self._lifeline:
                end.close()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=cancel)
            self._pool = None
        for end in self._lifeline:
            end.close()
        self._lifeline = ()

    def close(self, cancel: bool = False):
        try:
            self._shutdown(cancel)
        finally:
            for k, v in self._saved_env.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def __exit__(self, exc_type, *rest):
        self.close(cancel=exc_type is not None)
        return False


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise RuntimeError(
            "--scheduler needs Dask distributed, which is not installed; "
            "install the optional extra: pip install 'rkmpc-bench[dask]' (or 'dask[distributed]')"
        ) from exc
    return distributed


class DaskExecutor(JobExecutor):
    """Jobs on a running Dask distributed scheduler, via ``distributed.Client(address)``.

    The workers must be able to import ``rkmpc_bench``. Shards are written by
    the coordinator, so the workers need no shared file system. Workers started
    by a Dask nanny already get single-threaded BLAS (``distributed.nanny.pre-spawn-environ``).
    """

    def __init__(self, address: str, timeout: float = 30):
        distributed = _import_distributed()
        self._as_completed = distributed.as_completed
        self.client = distributed.Client(address, timeout=timeout, set_as_default=False)
        self.client.run(_limit_threads)
        self._checked = 0.0
        self._refresh_window()

    def _refresh_window(self) -> None:
        """Twice the cluster's threads in flight; rechecked every few seconds (workers may join)."""
        self.window = max(2, 2 * sum(self.client.nthreads().values()))
        self._checked = time.monotonic()

    def imap_unordered(self, fn, tasks):
        tasks = iter(tasks)
        pending: dict = {}
        done = self._as_completed(loop=self.client.loop)

        def submit():
            task = next(tasks, None)
            if task is None:
                return False
            fut = self.client.submit(fn, task, key=f"rkmpc-job-{task.job_id}-{time.time_ns()}")
            pending[fut.key] = task
            done.add(fut)
            return True

        while len(pending) < self.window and submit():
            pass
        for fut in done:
            task = pending.pop(fut.key)
            try:
                result = fut.result()
            except Exception as exc:  # a lost worker, an unpicklable result ...
                yield task, None, exc
            else:
                yield task, result, None
            fut.release()
            if time.monotonic() - self._checked > 5:
                self._refresh_window()
            while len(pending) < self.window and submit():
                pass

    def close(self):
        self.client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None) -> JobExecutor:
    """``scheduler`` -> :class:`DaskExecutor`; ``workers == 1`` -> serial; else a process pool."""
    if scheduler:
        return DaskExecutor(scheduler)
    workers = int(workers) if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise ValueError(f"workers: expected a positive integer, got {workers!r}")
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)


# ------------------------------------------------------------------ shards



def _shard_path(shard_dir: Path, job_id: str, lost: bool = False) -> Path:
    return shard_dir / (f"{job_id}.lost.pkl" if lost else f"{job_id}.pkl")


def _store(shard_dir: Path, info: dict, payload: bytes) -> None:
    lost = info["status"] == "lost"
    if lost and _shard_path(shard_dir, info["job_id"]).exists():
        return  # a forced rerun lost the job: the result of an earlier run stays valid
    write_bytes_atomic(_shard_path(shard_dir, info["job_id"], lost), payload)
    if not lost:
        _shard_path(shard_dir, info["job_id"], lost=True).unlink(missing_ok=True)


def _read_shard(path: Path, job_id: str) -> dict:
    """The contents of shard file ``path`` of job ``job_id``; ``RuntimeError`` if unreadable or another job's."""
    try:
        with open(path, "rb") as fh:
            shard = pickle.load(fh)
    except Exception as exc:
        raise RuntimeError(f"shard {path} is unreadable ({type(exc).__name__}: {exc})") from exc
    if (not isinstance(shard, dict) or shard.get("job_id") != job_id or shard.get("format") != SHARD_FORMAT
            or not all(k in shard for k in ("steps", "episodes", "plans"))):
        raise RuntimeError(f"shard {path} does not belong to job {job_id}")
    return shard


def _load_shard(shard_dir: Path, job_id: str) -> dict:
    for path in (_shard_path(shard_dir, job_id), _shard_path(shard_dir, job_id, lost=True)):
        if path.exists():
            return _read_shard(path, job_id)
    raise RuntimeError(f"no shard for job {job_id} in {shard_dir}")


def _set_aside_unreadable(shard_dir: Path, job_ids: Iterable[str]) -> list[str]:
    """Read every existing shard of ``job_ids`` in full, one at a time; move the unreadable ones (or another
    job's) into ``<shard_dir>/corrupt/``, so that they are recomputed. Returns ``"<file>: <why>"`` for each."""
    bad = []
    for job_id in job_ids:
        path = _shard_path(shard_dir, job_id)
        if not path.exists():
            continue
        try:
            _read_shard(path, job_id)
        except RuntimeError as exc:
            aside = shard_dir / "corrupt"
            aside.mkdir(exist_ok=True)
            os.replace(path, aside / path.name)
            cause = exc.__cause__
            bad.append(f"{path.name}: " + (f"{type(cause).__name__}: {cause}" if cause is not None
                                           else "another job's shard"))
    return bad


def _is_sweep_folder(name: str, path: Path) -> bool:
    """Whether results folder ``path`` is the sweep ``name``'s own, to resume: its ``config.yaml`` is that
    sweep's, or it holds nothing but ``shards/`` (a sweep killed before its first merge)."""
    entries = folder_entries(path)
    if entries and set(entries) <= {"shards"}:
        return True
    try:
        cfg = yaml.safe_load((path / "config.yaml").read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(cfg, dict) and isinstance(cfg.get("sweep"), dict) and cfg.get("name") == name


# ------------------------------------------------------------------ tables


def is_timing_column(name: str) -> bool:
    """Whether a column of a sweep table holds (or summarises) timings, which differ run to run."""
    if name in TIMING_COLUMNS:
        return True
    for suffix in ("_mean", "_ci95", "_median"):
        if name.endswith(suffix) and name[: -len(suffix)] in TIMING_COLUMNS:
            return True
    return False


def _t_halfwidth(values: pd.Series) -> tuple[float, float, int]:
    vals = pd.to_numeric(values, errors="coerce").astype(float)
    n = int(vals.count())
    mean = float(vals.mean()) if n else float("nan")
    if n < 2:
        return mean, float("nan"), n
    from scipy.stats import t

    return mean, float(t.ppf(0.975, n - 1) * vals.std(ddof=1) / math.sqrt(n)), n


def summarize_sweep(episodes: pd.DataFrame, param_columns: Iterable[str] = ()) -> pd.DataFrame:
    """One row per point x env x controller x scenario: :func:`summarize`'s columns plus t-intervals.

    The grouping is done here (one :func:`~rkmpc_bench.metrics.summarize` call
    per group), so it does not depend on what keys ``summarize`` groups by.
    """
    param_columns = list(param_columns)
    keys = ["point_id", "env", "controller", "scenario"]
    rows = []
    if episodes.empty:
        return pd.DataFrame(columns=keys[:1] + param_columns + keys[1:] + ["n_seeds"])
    for _, grp in episodes.groupby(keys, sort=False):
        base = summarize(grp.drop(columns=["point_id", *param_columns]))
        if len(base) != 1:
            raise RuntimeError(f"summarize returned {len(base)} rows for one group")
        first = grp.iloc[0]
        row = {"point_id": first["point_id"], **{c: first[c] for c in param_columns}}
        row.update(base.iloc[0].to_dict())
        ok = grp[grp["error"].fillna("") == ""]
        row = {**{k: row[k] for k in ["point_id", *param_columns, "env", "controller", "scenario"]},
               "n_seeds": int(grp["seed"].nunique()), **row}
        for metric in CI_METRICS:
            if metric in ok:
                mean, half, _ = _t_halfwidth(ok[metric])
                row[f"{metric}_mean"] = mean
                row[f"{metric}_ci95"] = half
        rows.append(row)
    return pd.DataFrame(rows)


class _CsvStream:
    """Rows appended chunk by chunk under a fixed header into a temp file, renamed on :meth:`commit`."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = Path(path), list(columns)
        fd, self.tmp = temp_sibling(self.path)
        self.fh = os.fdopen(fd, "w", newline="")
        self.fh.write(pd.DataFrame(columns=self.columns).to_csv(index=False, lineterminator="\n")
                      if self.columns else "\n")

    def append(self, frame: pd.DataFrame) -> None:
        if len(frame):
            frame.reindex(columns=self.columns).to_csv(self.fh, header=False, index=False, lineterminator="\n")

    def commit(self) -> None:
        self.fh.flush()
        os.fsync(self.fh.fileno())
        self.fh.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self.fh.close()
        Path(self.tmp).unlink(missing_ok=True)


class _RowBuffer:
    """Episode rows kept compact: buffered dicts become a columnar DataFrame chunk every ``chunk`` rows."""

    def __init__(self, chunk: int = 512):
        self.chunk, self.rows, self.frames = chunk, [], []

    def extend(self, rows: Iterable[dict]) -> None:
        self.rows.extend(rows)
        if len(self.rows) >= self.chunk:
            self.frames.append(pd.DataFrame(self.rows))
            self.rows = []

    def frame(self) -> pd.DataFrame:
        if self.rows:
            self.frames.append(pd.DataFrame(self.rows))
            self.rows = []
        if not self.frames:
            return pd.DataFrame()
        frames, self.frames = self.frames, []
        return frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)


def _with_lead(frame: pd.DataFrame, lead: dict) -> pd.DataFrame:
    frame = frame.copy()
    for k, v in reversed(list(lead.items())):
        frame.insert(0, k, [v] * len(frame))
    return frame


def _certified(sweep: Sweep, episodes: pd.DataFrame, out: Path) -> pd.DataFrame:
    """Certify every point's scenarios (cached) and add the yardstick columns to its episodes.

    Writes ``scenarios.csv`` (one row per point x scenario, led by ``point_id``)
    and returns the episodes with ``excess_violation`` and ``cost_regret``
    (:func:`rkmpc_bench.metrics.apply_certificates`). A grid over data or
    controllers leaves the certificates unchanged; the cache computes each once.
    """
    from .certify import write_scenarios
    from .runner import certify_scenarios

    frames, parts = [], []
    for p in sweep.points:
        mask = episodes["point_id"] == p.point_id
        if not mask.any():
            continue
        scen = certify_scenarios(p.experiment)
        parts.append(apply_certificates(episodes[mask], scen))
        frames.append(scen.assign(point_id=p.point_id)[["point_id", *scen.columns]])
    write_scenarios(pd.concat(frames, ignore_index=True), out)
    return pd.concat(parts, ignore_index=True) if parts else episodes


def _merge(sweep: Sweep, jobs: list[Job], shard_dir: Path, out: Path, certify: bool = True
           ) -> tuple[pd.DataFrame, pd.DataFrame, int]:
    """Merge the shards of ``jobs`` into the four tables and ``task.json`` of ``out``; return (episodes, summary,
    stale).

    With ``certify``, the scenarios are certified under the true model first
    (:func:`_certified`: ``scenarios.csv``, ``excess_violation``, ``cost_regret``).

    ``stale`` counts the shards computed by other code than the current one.

    Two passes over the shards, one shard in memory at a time: the first
    collects the episode rows and the column sets, the second streams the step
    and plan rows to their files.
    """
    params = sweep.param_columns
    leads = [{"point_id": p.point_id, **p.columns()} for p in sweep.points]
    episode_rows = _RowBuffer()
    step_cols: dict[str, None] = {}
    plan_cols: dict[str, None] = {}
    stale, current = set(), code_fingerprint()
    for job in jobs:
        shard = _load_shard(shard_dir, job.job_id)
        if shard.get("code") not in (None, current):
            stale.add(job.job_id)
        episode_rows.extend({**leads[job.point], **row} for row in shard["episodes"])
        step_cols.update(dict.fromkeys(shard["steps"].columns))
        plan_cols.update(dict.fromkeys(shard["plans"].columns))
        del shard
    lead_cols = ["point_id", *params]
    streams = {
        "steps": _CsvStream(out / "steps.csv", lead_cols + list(step_cols) if step_cols else []),
        "plans": _CsvStream(out / "plans.csv", lead_cols + list(plan_cols) if plan_cols else []),
    }
    try:
        for job in jobs:
            shard = _load_shard(shard_dir, job.job_id)
            for name, stream in streams.items():
                if len(shard[name]):
                    stream.append(_with_lead(shard[name], leads[job.point]))
            del shard
        for stream in streams.values():
            stream.commit()
    except BaseException:
        for stream in streams.values():
            stream.abort()
        raise
    episodes = episode_rows.frame()
    if len(episodes):
        leading = lead_cols + list(EPISODE_COLUMNS)
        episodes = episodes.reindex(columns=leading + [c for c in episodes.columns if c not in leading])
    if certify and len(episodes):
        episodes = _certified(sweep, episodes, out)
    summary = summarize_sweep(episodes, params)
    stream = _CsvStream(out / "episodes.csv", list(episodes.columns))
    try:
        for start in range(0, len(episodes), 2048):  # no CSV text of the whole table in memory
            stream.append(episodes.iloc[start:start + 2048])
        stream.commit()
    except BaseException:
        stream.abort()
        raise
    write_csv_atomic(summary, out / "summary.csv")
    write_task_file(out, sweep_record((p.point_id, p.experiment.to_dict()) for p in sweep.points))
    return episodes, summary, len(stale)


# ------------------------------------------------------------------ runner


@dataclass
class SweepResult:
    """What a sweep did and where its tables are (``steps.csv``/``plans.csv`` stay on disk)."""

    output_dir: Path
    episodes: pd.DataFrame
    summary: pd.DataFrame
    n_jobs: int
    param_columns: list[str] = field(default_factory=list)
    computed: list[str] = field(default_factory=list)  # job ids run by this call
    skipped: int = 0  # jobs whose shard already existed
    failed_jobs: int = 0  # jobs with an error in any episode (this run and cached)
    lost_jobs: int = 0  # jobs whose worker died (retried by the next run)
    wall_time_s: float = float("nan")  # the whole call
    job_time_s: float = float("nan")  # running the jobs (executor start-up included)
    merge_time_s: float = float("nan")  # merging the shards into the tables
    job_cpu_s: float = 0.0  # CPU time the jobs of this run used in their workers
    stale_shards: int = 0  # merged shards computed by other code than the current one (see code_fingerprint)
    corrupt_shards: list[str] = field(default_factory=list)  # unreadable shards set aside and recomputed


def _metadata(sweep: Sweep, n_jobs: int) -> dict:
    return {
        "name": sweep.name,
        "sweep": {"grid": sweep.grid, "groups": sweep.groups},
        "n_points": len(sweep.points),
        "n_jobs": n_jobs,
        "base_config": sweep.base_config,
        "points": [{"point_id": p.point_id, "params": p.params} for p in sweep.points],
        "run": {"kind": "sweep", "partial": False, "jobs": n_jobs},
    }


def run_sweep(source, output_dir: str | Path | None = None, workers: int | None = None,
              scheduler: str | None = None, force: bool = False, progress: bool = True,
              executor: JobExecutor | None = None, certify: bool = True, overwrite: bool = False) -> SweepResult:
    """Run every job of a sweep that has no shard yet (all of them if ``force``), then merge the tables.

    ``source`` is a :class:`Sweep`, a YAML path, a shipped config name or a raw
    mapping. ``workers``/``scheduler`` choose the executor (:func:`make_executor`;
    ``workers=None`` means one per CPU) unless an ``executor`` is given (it is
    not closed here). Tables go to ``output_dir`` (default: the config's
    ``output``, else ``results/<name>``).

    The folder (:class:`rkmpc_bench.outdir.StagedFolder`) is checked and
    locked before any work. A new folder, or this sweep's own (its
    ``config.yaml`` names this sweep, or it holds only ``shards/``), keeps its
    shards in place as jobs finish, so an interrupted or killed sweep resumes;
    a folder holding other results is refused unless ``overwrite``, and then
    replaced only by the complete new sweep. Every existing shard is read
    before any job is scheduled: unreadable ones are moved into
    ``shards/corrupt/``, recomputed and reported (a warning, and
    ``SweepResult.corrupt_shards``). The tables are merged into a staging
    folder (the shards hard-linked into it) that replaces the old folder as a
    whole. An interrupt (KeyboardInterrupt, SIGINT / SIGTERM) stops the
    workers and raises :class:`~rkmpc_bench.outdir.Interrupted`, the tables
    unchanged and the finished shards kept.
    """
    from tqdm.auto import tqdm

    t_start = time.perf_counter()
    sweep = load_sweep(source)  # validates every point before any work
    source_revision()           # the code that runs, read now (versions.json is written at the merge)
    out = Path(output_dir) if output_dir is not None else sweep.output_dir()
    with StagedFolder(out, overwrite=overwrite, resumable=functools.partial(_is_sweep_folder, sweep.name)) as stage:
        if stage.mode == "overwrite":   # another run's folder: its shards are not ours, and it stays until we finish
            shard_dir = stage.path / "shards"
        else:   # shards accumulate in place: a killed sweep resumes from them
            shard_dir = out / "shards"
            for tmp in out.glob(".*.tmp"):   # merge temporaries that older versions left in the folder
                tmp.unlink(missing_ok=True)
        shard_dir.mkdir(parents=True, exist_ok=True)
        for tmp in shard_dir.glob(".*.tmp"):  # left by a killed run
            tmp.unlink(missing_ok=True)
        jobs = plan_jobs(sweep)
        unique: dict[str, Job] = {}
        for job in jobs:  # two points may resolve to the same job
            unique.setdefault(job.job_id, job)
        corrupt = [] if force else _set_aside_unreadable(shard_dir, unique)
        if corrupt:
            warnings.warn(f"{len(corrupt)} unreadable shard(s) moved to {shard_dir / 'corrupt'} and recomputed: "
                          + "; ".join(corrupt), stacklevel=2)
        todo = [j for j in unique.values() if force or not _shard_path(shard_dir, j.job_id).exists()]
        skipped = len(unique) - len(todo)

        computed: list[str] = []
        failed = lost = 0
        cpu = 0.0
        t_jobs = t_merge = time.perf_counter()
        try:
            with contextlib.ExitStack() as stack:
                if todo and executor is None:
                    executor = stack.enter_context(make_executor(workers, scheduler))
                bar = stack.enter_context(tqdm(total=len(todo), disable=not progress, unit="job",
                                               dynamic_ncols=True, desc=f"{sweep.name} ({skipped} cached)"))
                bar.set_postfix(failed=0, refresh=False)
                if todo:
                    tasks = (_task(sweep, j) for j in todo)
                    for task, result, exc in executor.imap_unordered(_execute, tasks):
                        info, payload = result if exc is None else _lost_shard(task, exc)
                        _store(shard_dir, info, payload)
                        del result, payload
                        computed.append(info["job_id"])
                        failed += info["failed_episodes"] > 0
                        lost += info["status"] == "lost"
                        cpu += info["cpu_s"]
                        bar.set_postfix(failed=failed, refresh=False)
                        bar.update(1)

            t_merge = time.perf_counter()
            episodes, summary, stale = _merge(sweep, jobs, shard_dir, stage.path, certify=certify)
            write_metadata(stage.path, _metadata(sweep, len(jobs)))
            if stage.mode != "overwrite":
                stage.carry_over("shards")
        except KeyboardInterrupt as exc:
            kept = ("discarded with the unfinished replacement (--overwrite); the old folder is unchanged"
                    if stage.mode == "overwrite" else f"kept in {shard_dir}; rerun the same command to resume")
            raise Interrupted.of(exc, f"interrupted by {interrupt_signal(exc)}: {len(computed)} of "
                                      f"{len(todo)} jobs to run had finished, their shards {kept}; the tables of "
                                      f"{out} are as they were") from None
        stage.commit()
    t_end = time.perf_counter()
    if stale:
        warnings.warn(f"{stale} of the merged shards in {out / 'shards'} were computed by other code than the "
                      "current one (rkmpc_bench sources changed since); rerun with force=True (--force) if the "
                      "change affects results", stacklevel=2)
    failed_jobs = 0
    if len(episodes):
        err = episodes["error"].fillna("").astype(str) != ""
        failed_jobs = int(episodes.loc[err, ["point_id", "scenario", "seed"]].drop_duplicates().shape[0])
    return SweepResult(out, episodes, summary, len(jobs), sweep.param_columns, computed, skipped, failed_jobs,
                       lost, t_end - t_start, t_merge - t_jobs, t_end - t_merge, cpu, stale, corrupt)


# --------------------------------------------------------------------- CLI


def _fmt_rate(rate, lo, hi) -> str:
    if not np.isfinite(rate):
        return "-"
    return f"{100 * rate:.0f}% [{100 * lo:.0f},{100 * hi:.0f}]"


def _print_sweep_summary(result: SweepResult, params: list[str], max_rows: int = 40) -> None:
    s = result.summary
    print(f"{result.n_jobs} jobs: {len(result.computed)} run, {result.skipped} cached, "
          f"{result.failed_jobs} with errors, {result.lost_jobs} lost; {result.wall_time_s:.1f} s")
    if result.corrupt_shards:
        print(f"warning: {len(result.corrupt_shards)} unreadable shards were moved to shards/corrupt/ and "
              "recomputed: " + "; ".join(result.corrupt_shards))
    if result.stale_shards:
        print(f"warning: {result.stale_shards} cached shards were computed by other code than the current one; "
              "rerun with --force if the change affects results")
    if s.empty:
        return
    view = s[["point_id", *params, "scenario", "controller", "n_seeds"]].copy()
    view["violating runs"] = [_fmt_rate(r, lo, hi) for r, lo, hi in
                              zip(s["violation_run_rate"], s["violation_run_rate_lo"], s["violation_run_rate_hi"])]
    view["reached"] = [_fmt_rate(r, lo, hi) for r, lo, hi in
                       zip(s["reached_target_rate"], s["reached_target_rate_lo"], s["reached_target_rate_hi"])]
    if "final_error_mean" in s:
        view["final err"] = [f"{m:.3g} ± {c:.2g}" if np.isfinite(m) else "-"
                             for m, c in zip(s["final_error_mean"], s["final_error_ci95"])]
    print(view.head(max_rows).to_string(index=False))
    if len(view) > max_rows:
        print(f"... {len(view) - max_rows} more rows")
    print(f"\nresults: {result.output_dir}/ (summary.csv, episodes.csv, steps.csv, plans.csv, shards/)")


def cmd_sweep(args) -> int:
    """``rkmpc-bench sweep``: exit 0 when the sweep ran (failed jobs are data), 2 on a bad option, 1 when workers
    cannot start. A bad config or output is raised, for :func:`rkmpc_bench.cli.main` to print in one line (exit 2)."""
    if args.workers is not None and args.workers < 1:
        print(f"rkmpc-bench: error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.workers is not None and args.scheduler:
        print("rkmpc-bench: error: give --workers or --scheduler, not both", file=sys.stderr)
        return 2
    try:
        result = run_sweep(args.config, output_dir=args.output, workers=args.workers, scheduler=args.scheduler,
                           force=args.force, progress=not args.no_progress, certify=not args.no_certify,
                           overwrite=args.overwrite)
    except RuntimeError as exc:  # workers that cannot start, an unreachable scheduler, a shard gone bad
        print(f"rkmpc-bench: {type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    _print_sweep_summary(result, result.param_columns)
    return 0


def add_cli(subparsers) -> argparse.ArgumentParser:
    """Add ``sweep CONFIG [--workers N] [--scheduler ADDRESS] [--force] [--output DIR] [--no-progress]``."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep (points x seeds x scenarios), resumable, in parallel",
        description="Run every job of a sweep config that has no shard yet, then merge the tables. "
                    "Rerunning resumes; --force recomputes.")
    p.add_argument("config", help="a sweep YAML (an experiment config with an optional `sweep: {grid: ...}`) "
                                  "or a shipped config name")
    p.add_argument("--workers", "-j", type=int, default=None,
                   help="parallel local processes (default: the CPU count; 1 runs in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask distributed scheduler, e.g. tcp://host:8786 (needs the dask extra)")
    p.add_argument("--force", action="store_true", help="recompute every job, ignoring existing shards")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a folder that holds other results (a run's, another sweep's); this sweep's own "
                        "folder is resumed without it")
    p.add_argument("--output", "-o", help="results folder (default: results/<config name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-certify", action="store_true",
                   help="skip the scenario certificates under the true model (scenarios.csv, excess_violation, cost_regret)")
    p.set_defaults(func=cmd_sweep)
    return p
