"""Training data collected through the gymnasium API.

Controllers learn from a :class:`Dataset`: whole trajectories kept apart (so
no delay window of the Hankel lifting ever straddles two of them), plus the
:class:`~rkmpc_bench.task.Task` the environment declared while they were
recorded. Data is collected with :func:`collect`, which only calls
``env.reset`` and ``env.step``: the dynamics stay hidden.

The paper's recipe (Sec. IV-A) is the default: every trajectory starts at the
evaluation initial state and applies i.i.d. random inputs inside the input set
(5 trajectories x 6 steps, ``N_D = 30``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .task import Task

__all__ = ["Trajectory", "Dataset", "collect", "uniform_box_policy", "ControllerExploration"]


@dataclass(frozen=True)
class Trajectory:
    """One recorded trajectory.

    Attributes
    ----------
    states : ndarray, shape (T + 1, n)
        ``x_0, ..., x_T``.
    actions : ndarray, shape (T, m)
        ``u_0, ..., u_{T-1}``; ``u_t`` moved the system from ``x_t`` to ``x_{t+1}``.
    """

    states: np.ndarray
    actions: np.ndarray

    def __post_init__(self):
        s = np.asarray(self.states, dtype=float)
        a = np.asarray(self.actions, dtype=float)
        if s.ndim != 2 or a.ndim != 2 or s.shape[0] != a.shape[0] + 1:
            raise ValueError(
                f"trajectory: states must be (T+1, n) and actions (T, m), got {s.shape} and {a.shape}"
            )
        if not (np.all(np.isfinite(s)) and np.all(np.isfinite(a))):
            raise ValueError("trajectory: states and actions must be finite")
        object.__setattr__(self, "states", s)
        object.__setattr__(self, "actions", a)

    @property
    def length(self) -> int:
        return self.actions.shape[0]


@dataclass(frozen=True)
class Dataset:
    """Trajectories plus the task under which they were recorded.

    ``policy`` is the controller the data were collected around when the
    data-collection policy was one (``data.policy: {controller: ...}``, a
    :class:`ControllerExploration`; its controller without the exploration
    noise), else ``None``. A controller may use it as its declared safe
    default (``rkmpc``'s ``safe_default``); it is metadata, not data, and is
    not compared.
    """

    trajectories: tuple[Trajectory, ...]
    task: Task
    policy: object = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        trajs = tuple(self.trajectories)
        if not trajs:
            raise ValueError("dataset: needs at least one trajectory")
        n, m = self.task.n, self.task.m
        for k, tr in enumerate(trajs):
            if tr.states.shape[1] != n or tr.actions.shape[1] != m:
                raise ValueError(
                    f"dataset.trajectories[{k}]: expected {n} states and {m} inputs, "
                    f"got {tr.states.shape[1]} and {tr.actions.shape[1]}"
                )
        object.__setattr__(self, "trajectories", trajs)

    @property
    def n_transitions(self) -> int:
        """``N_D``, the number of recorded transitions."""
        return sum(tr.length for tr in self.trajectories)

    def extended(self, trajectories: Sequence[Trajectory]) -> "Dataset":
        """A dataset with more trajectories appended."""
        return Dataset(self.trajectories + tuple(trajectories), self.task, self.policy)


Policy = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def uniform_box_policy(low, high) -> Policy:
    """I.i.d. inputs uniform in the box ``[low, high]`` (the paper's 'random control')."""
    low = np.asarray(low, dtype=float)
    high = np.asarray(high, dtype=float)

    def policy(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(low, high)

    return policy


class ControllerExploration:
    """Exploration around a baseline controller: its action plus i.i.d. uniform noise.

    ``action = clip(controller.act(obs) + U(-noise, noise), low, high)`` per
    component. :func:`collect` calls :meth:`reset` at the start of every
    trajectory, so a stateful controller (e.g. with an integrator) starts
    fresh each time. The controller must be fitted already (a classical
    baseline such as ``pid-hover`` needs no data).
    """

    def __init__(self, controller, noise: float, low, high):
        if not (np.isfinite(noise) and noise >= 0):
            raise ValueError(f"data.policy.noise: expected a nonnegative number, got {noise!r}")
        self.controller, self.noise = controller, float(noise)
        self.low, self.high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)

    def reset(self, obs, task) -> None:
        self.controller.reset(np.asarray(obs, dtype=float), task)

    def __call__(self, obs, rng: np.random.Generator) -> np.ndarray:
        a = np.asarray(self.controller.act(np.asarray(obs, dtype=float)), dtype=float)
        a = a + rng.uniform(-self.noise, self.noise, size=a.shape)
        return np.clip(a, self.low, self.high)


def collect(
    env,
    n_trajectories: int,
    steps: int,
    seed: int,
    policy: Policy | None = None,
    reset_options: dict | None = None,
    action_scale: float = 1.0,
) -> Dataset:
    """Record ``n_trajectories`` trajectories of ``steps`` transitions through the env API.

    Parameters
    ----------
    env : gymnasium.Env
        Any env that declares a :class:`Task` (read with
        ``env.get_wrapper_attr("task")`` after each reset).
    n_trajectories, steps : int
        How many trajectories, and how many transitions each (``N_D`` = product).
    seed : int
        Trajectory ``k`` starts with ``env.reset(seed=1000 * seed + k)``; the
        policy's generator is ``numpy.random.default_rng(seed)``, shared by
        all trajectories.
    policy : callable ``(obs, rng) -> action``, optional
        Defaults to i.i.d. uniform inputs on the action Box, shrunk about its
        centre by ``action_scale``. If it has a ``reset(obs, task)`` method, it
        is called at the start of every trajectory.
    reset_options : dict, optional
        Passed to every ``env.reset`` (e.g. the evaluation ``initial_state``).

    A trajectory that terminates early is kept up to its last transition.
    """
    if n_trajectories < 1 or steps < 1:
        raise ValueError(f"data: n_trajectories and steps must be >= 1, got {n_trajectories} and {steps}")
    if not (0.0 < action_scale <= 1.0):
        raise ValueError(f"data.action_scale: must be in (0, 1], got {action_scale!r}")
    rng = np.random.default_rng(seed)
    if policy is None:
        low = np.asarray(env.action_space.low, dtype=float)
        high = np.asarray(env.action_space.high, dtype=float)
        mid, half = 0.5 * (low + high), 0.5 * (high - low) * action_scale
        policy = uniform_box_policy(mid - half, mid + half)
    trajectories = []
    task = None
    for k in range(n_trajectories):
        obs, _ = env.reset(seed=int(seed) * 1000 + k, options=reset_options)
        task = env.get_wrapper_attr("task")
        if hasattr(policy, "reset"):
            policy.reset(obs, task)
        states, actions = [np.asarray(obs, dtype=float)], []
        for _ in range(steps):
            a = np.asarray(policy(states[-1], rng), dtype=float)
            obs, _, terminated, truncated, _ = env.step(a.astype(env.action_space.dtype))
            actions.append(a)
            states.append(np.asarray(obs, dtype=float))
            if terminated or truncated:
                break
        trajectories.append(Trajectory(np.array(states), np.array(actions)))
    baseline = policy.controller if isinstance(policy, ControllerExploration) else None
    return Dataset(tuple(trajectories), task, baseline)
