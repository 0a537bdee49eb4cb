"""The controller interface of the suite and its per-step statistics.

Every controller is data-driven and model-agnostic about the env:

* ``fit(dataset)`` learns from recorded transitions (a
  :class:`rkmpc_bench.data.Dataset`) and returns ``self``;
* ``reset(obs, task)`` starts an episode from the first observation and the
  env's declared :class:`rkmpc_bench.task.Task` (constraints, input set,
  target, sampling time);
* ``act(obs)`` returns the action for the current observation;
* ``observe(obs)`` (optional) learns from the transition that has just
  ended at ``obs``, after ``env.step`` and before the next ``act(obs)``.

The split is real-time MPC's: ``act`` is the *latency* (measurement to
input: lifting, problem data, solve) and ``observe`` the *update* (online
refit, error pool, tube or calibration), timed apart by the runner
(:func:`timed_act`, :func:`timed_observe`). A controller that learns
online must give the same input whether or not ``observe`` was called:
``act(obs)`` on an observation that was not observed does the update
itself first (and reports its time in ``StepStats.update_time_s``), so a
loop that only calls ``act`` still works. In a loop that learns before it
acts, as the runner's, both have to finish between one measurement and the
next input; the runner's ``deadline_miss_rate`` counts their sum against
the task's sampling time.

After every ``act`` the controller's :attr:`Controller.last_stats` holds a
:class:`StepStats` (solver time, status, objective, fallback). The wall time
of a step is measured by the runner around ``act`` so that it is measured the
same way for every controller (:func:`timed_act`, which also clears
``last_stats`` before the call: a controller that does not set it gets a
step of status ``"unreported"`` and a warning, never the previous step's
statistics). ``run_info()`` returns per-run diagnostics
(e.g. ``L_eps``, ``A_norm``) that the runner writes into ``episodes.csv``.
"""
from __future__ import annotations

import time
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Controller", "StepStats", "SOLVED_STATUSES", "UNREPORTED", "timed_act", "timed_observe",
           "reported_stats"]

#: The status of a step whose ``act`` did not set :attr:`Controller.last_stats`.
UNREPORTED = "unreported"

#: Solver statuses counted as a successful solve.
SOLVED_STATUSES = frozenset({"optimal", "optimal_inaccurate"})


@dataclass
class StepStats:
    """What one control step did.

    Attributes
    ----------
    solver_time_s : float
        Time spent inside the solver(s) in seconds, as reported by them
        (summed over every problem solved in this step).
    status : str
        Status of the step's main problem (``"optimal"``, ``"infeasible"``, ...).
    objective : float
        Optimal value of the main problem (NaN if unsolved).
    fallback : str
        ``""`` when the main problem's solution was applied; otherwise the
        name of the fallback that produced the action (``"shifted"``,
        ``"default"``, ...).
    planned_states : ndarray (T + 1, n) or None
        The state trajectory the controller planned at this step (for MPC:
        ``C Psi_k`` of the nominal prediction or of the surrogate trajectory (10)),
        ``k = 0..T``. Recorded in ``plans.csv`` at the experiment's ``plan_steps``.
    backoffs : ndarray (T + 1, n_s) or None
        The back-off of every state constraint at every planned step (the
        ``Gamma_{i,k}`` of (12); zero at ``k = 0`` and for nominal controllers).
    planned_inputs : ndarray (T, m) or None
        The actions of the plan, ``u_0..u_{T-1}`` (action units). With
        ``planned_states`` and ``backoffs`` the runner checks the plan's tube on
        the true system: it rolls the env's true model forward open loop with
        these inputs from the true state and compares step ``k`` with the
        back-offs (tube validity, :mod:`rkmpc_bench.tube_check`).
    update_time_s : float
        Time spent *inside this* ``act`` learning from the transition that
        led to this step (online refit, error pool, tube or calibration
        update), in seconds: only when ``observe`` was not called for this
        observation (otherwise 0, the update was timed around ``observe``);
        0 for a controller that learns nothing online.
    extra : dict
        Controller-specific per-step values, not tabulated.
    """

    solver_time_s: float = 0.0
    status: str = "optimal"
    objective: float = float("nan")
    fallback: str = ""
    planned_states: np.ndarray | None = None
    backoffs: np.ndarray | None = None
    planned_inputs: np.ndarray | None = None
    extra: dict = field(default_factory=dict)
    update_time_s: float = 0.0


class Controller(ABC):
    """Base class of every controller (see the module docstring)."""

    #: Registry name, set by subclasses.
    name: str = "controller"

    def __init__(self):
        self.last_stats = StepStats()

    @abstractmethod
    def fit(self, dataset) -> "Controller":
        """Learn from ``dataset``; return ``self``."""

    @abstractmethod
    def reset(self, obs: np.ndarray, task) -> None:
        """Start an episode at observation ``obs`` for ``task``."""

    @abstractmethod
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Return the action for observation ``obs`` and set :attr:`last_stats`."""

    def observe(self, obs: np.ndarray) -> None:
        """Learn from the transition that has just ended at observation ``obs`` (after ``env.step``).

        Called at most once per observation, before ``act(obs)``. The default
        learns nothing; online controllers override it (see the module docstring).
        """

    def validate(self, task) -> None:
        """Check the parameters against ``task`` before any work (raise ``ValueError`` naming the field).

        Called by the runner's config validation, so that e.g. a weight of the
        wrong size fails before data is collected. The default checks nothing.
        """

    def run_info(self) -> dict:
        """Per-run diagnostics written into ``episodes.csv`` (may be empty)."""
        return {}


def timed_act(controller: Controller, obs) -> tuple[np.ndarray, "StepStats", float, float]:
    """``controller.act(obs)`` timed: ``(u, stats, wall_s, cpu_s)``, with the statistics that call reported.

    ``wall_s`` is the wall clock (``time.perf_counter``), ``cpu_s`` the
    calling thread's CPU time (``time.thread_time``, not inflated by other
    processes on the machine).

    ``last_stats`` is cleared before the call, so statistics left over from
    the previous step can never be read as this step's; when ``act`` does not
    set them the step gets ``StepStats(status="unreported")`` and a
    ``RuntimeWarning`` (recorded in the run's ``warnings`` column).
    """
    controller.last_stats = None
    c0 = time.thread_time()
    t0 = time.perf_counter()
    u = controller.act(obs)
    wall = time.perf_counter() - t0
    cpu = time.thread_time() - c0
    return u, reported_stats(controller), wall, cpu


def timed_observe(controller: Controller, obs) -> float:
    """``controller.observe(obs)`` timed (wall clock, s): the step's update time, apart from its latency."""
    t0 = time.perf_counter()
    controller.observe(obs)
    return time.perf_counter() - t0


def reported_stats(controller: Controller) -> "StepStats":
    """The statistics of the ``act`` call just made, after ``last_stats`` was cleared (see :func:`timed_act`)."""
    stats = controller.last_stats
    if not isinstance(stats, StepStats):
        warnings.warn(f"{type(controller).__name__}.act did not set last_stats (a StepStats): its steps are "
                      f"recorded with status {UNREPORTED!r}", RuntimeWarning, stacklevel=3)
        stats = StepStats(solver_time_s=float("nan"), status=UNREPORTED)
        controller.last_stats = stats
    return stats
