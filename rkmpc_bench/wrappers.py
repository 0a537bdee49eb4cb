"""Bring your own environment: attach a :class:`~rkmpc_bench.task.Task` to any gymnasium env.

The suite's controllers see an environment only through what it declares,
a :class:`~rkmpc_bench.task.Task` (safe set ``P x <= q``, input set
``H u <= g``, target, sampling time, names). The suite's own envs declare one;
:class:`TaskWrapper` lets any gymnasium env with a ``Box`` action space (and a
``Box`` observation space, or a user map from observations to states) take
part in the benchmark:

* it attaches the task (state box or polytope; input set defaulting to the
  action box; target; ``dt``, by default the inner env's ``dt`` attribute;
  state and input names),
* it maps observations to states with an optional ``obs_to_state`` (the
  wrapper's observation *is* the state the task speaks about),
* it adds the suite's info keys to every ``reset`` / ``step``:
  ``constraint_values``, ``constraint_violation``, ``cost``,
  ``tracking_error``, ``state`` (and ``action_clipped``, ``applied_action`` on
  ``step``); an info key of the inner env with one of these names is kept as
  ``base_<key>``,
* it accepts ``reset(options={"initial_state": x, "target": r})``; setting
  the state needs a ``set_state(inner_env, x) -> observation`` function, since
  gymnasium has no standard API for it. ``"initial_state": "random"`` (or no
  initial state) keeps the inner env's own random reset; every other option
  key is passed on to the inner env.

Actions are clipped to the action box before they reach the inner env; the
reward and the termination flags are the inner env's, unchanged.

Where the task lives
--------------------
The wrapper has a ``task`` property. The suite itself (the runner, data
collection, config validation, the certificates and ``task.json``) reads the
task with ``env.get_wrapper_attr("task")``, which finds the outermost declared
task, so it sees the wrapper's task whatever ``expose_task`` says. For readers
that look at ``env.unwrapped.task`` instead (which reaches the *innermost* env
and so skips every wrapper), the wrapper also publishes its task as the
attribute ``task`` of the inner env's ``unwrapped`` (refreshed at every reset,
as the target may change) -- but only when that env declares no task of its
own (``expose_task="auto"``, the default); ``expose_task=False`` never
publishes it.

Example: gymnasium's Pendulum with a rate constraint
----------------------------------------------------
``Pendulum-v1`` observes ``[cos th, sin th, thdot]`` and keeps its state
``[th, thdot]`` in ``env.unwrapped.state`` (``th = 0`` is upright; the torque
is bounded by 2, ``dt = 0.05`` s). A task on ``x = [th, thdot]`` with the
rate bound ``|thdot| <= 1.5`` and the upright target::

    import gymnasium as gym
    import numpy as np
    from rkmpc_bench.wrappers import (TaskWrapper, pendulum_obs_to_state,
                                      pendulum_set_state, register_wrapped)

    env = TaskWrapper(
        gym.make("Pendulum-v1"),
        target=[0.0, 0.0],
        state_lower=[-np.inf, -1.5], state_upper=[np.inf, 1.5],
        state_names=("theta", "theta_dot"),
        obs_to_state=pendulum_obs_to_state,   # [cos, sin, thdot] -> [atan2(sin, cos), thdot]
        set_state=pendulum_set_state,         # env.unwrapped.state = [th, thdot]; returns the observation
    )
    obs, info = env.reset(seed=0, options={"initial_state": [0.3, 0.0]})
    env.task.dt                 # 0.05, read from env.unwrapped.dt
    info["constraint_values"]   # P x - q = [0 - 1.5, -0 - 1.5]

    # the same through gym.make (what a config's env.id needs):
    register_wrapped("mylab/PendulumRate-v1", "Pendulum-v1",
                     target=[0.0, 0.0], state_lower=[-np.inf, -1.5], state_upper=[np.inf, 1.5],
                     state_names=("theta", "theta_dot"),
                     obs_to_state=pendulum_obs_to_state, set_state=pendulum_set_state)
    env = gym.make("mylab/PendulumRate-v1", g=9.81,   # constructor arguments of Pendulum
                   task_overrides={"state_upper": [np.inf, 1.0]})   # TaskWrapper arguments

The suite registers exactly this example as ``rkmpc_bench/PendulumWrapped-v0``
(:func:`pendulum_task_env`, rate bound 1.5, 200 steps); ``configs/pendulum_wrapped.yaml``
runs the controllers on it.

A config can name an env registered this way only if the registration has
run before the config is validated: register it in a module imported first
(the suite's own example is registered by ``import rkmpc_bench``).
"""
from __future__ import annotations

import inspect
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .task import Task, box_polytope
from .true_model import TrueModel
from .validation import as_finite_vector

__all__ = [
    "TaskWrapper",
    "register_wrapped",
    "make_wrapped",
    "pendulum_obs_to_state",
    "pendulum_set_state",
    "pendulum_task_env",
    "PENDULUM_RATE_BOUND",
]

#: Info keys the wrapper sets (an inner env's key of the same name becomes ``base_<key>``).
INFO_KEYS = ("constraint_values", "constraint_violation", "cost", "tracking_error", "state",
             "action_clipped", "applied_action")

_OPTION_KEYS = ("initial_state", "target")
_OBS_BOUND = np.finfo(np.float64).max / 2.0

# Set on an inner env whose ``task`` attribute a TaskWrapper published.
_PUBLISHED_FLAG = "_rkmpc_task_published"


class TaskWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Attach a :class:`~rkmpc_bench.task.Task` to a gymnasium env (see the module docstring).

    Parameters
    ----------
    env : gymnasium.Env
        The inner env; its action space must be a 1-D ``Box`` (finite bounds
        unless ``H, g`` are given), its observation space a ``Box`` unless
        ``obs_to_state`` is given.
    target : array_like, shape (n,)
        Default target state; ``n`` is the state dimension.
    state_lower, state_upper : array_like, shape (n,), optional
        State box (``-inf`` / ``inf`` entries constrain nothing). Exclusive
        with ``P, q``. Neither: no state constraint.
    P, q : array_like, shapes (k, n) and (k,), optional
        State polytope ``P x <= q``.
    H, g : array_like, shapes (k, m) and (k,), optional
        Input polytope ``H u <= g`` in action units; default: the action box.
    dt : float, optional
        Sampling time in seconds; default: the inner env's ``unwrapped.dt``.
    state_names, input_names : sequence of str, optional
        Defaults ``x0, x1, ...`` and ``u0, u1, ...``.
    state_units, input_units : sequence of str, optional
        Units of the states and inputs, one string per name (``"-"`` for a
        dimensionless one); default: not declared.
    obs_to_state : callable ``obs -> state``, optional
        Maps an inner observation to the ``n``-vector state; the wrapper's
        observations are then these states (float64). Default: the
        observation itself is the state.
    set_state : callable ``(inner_env, state) -> observation``, optional
        Puts the inner env into ``state`` and returns its observation there;
        needed for ``reset(options={"initial_state": x})``.
    expose_task : {"auto", True, False}
        Publish the task as ``env.unwrapped.task`` for readers that look
        there: ``"auto"`` when the inner env declares no task of its own,
        ``True`` as well but raise if it does, ``False`` never.
    true_model : TrueModel or callable ``inner_env -> TrueModel``, optional
        The env's true discrete-time model in the wrapper's state coordinates
        (:class:`rkmpc_bench.true_model.TrueModel`), for the privileged parts
        of the suite only: the ``oracle-nmpc`` controller, the scenario
        certificates and the tube check on the true system. Data-driven
        controllers never see it. Without one, those yardsticks are skipped
        for this env (and the tables say so).

    Raises
    ------
    ValueError
        Naming the offending argument.
    """

    def __init__(
        self,
        env: gym.Env,
        target: Sequence[float],
        *,
        state_lower: Sequence[float] | None = None,
        state_upper: Sequence[float] | None = None,
        P=None,
        q=None,
        H=None,
        g=None,
        dt: float | None = None,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        state_units: Sequence[str] | None = None,
        input_units: Sequence[str] | None = None,
        obs_to_state: Callable[[np.ndarray], np.ndarray] | None = None,
        set_state: Callable[[gym.Env, np.ndarray], Any] | None = None,
        expose_task: str | bool = "auto",
        true_model=None,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, target=target, state_lower=state_lower, state_upper=state_upper, P=P, q=q, H=H, g=g, dt=dt,
            state_names=state_names, input_names=input_names, state_units=state_units, input_units=input_units,
            obs_to_state=obs_to_state, set_state=set_state, expose_task=expose_task, true_model=true_model,
        )
        gym.Wrapper.__init__(self, env)
        act = env.action_space
        if not isinstance(act, spaces.Box) or len(act.shape) != 1:
            raise ValueError(f"env.action_space: TaskWrapper needs a 1-D Box action space, got {act!r}")
        if obs_to_state is None and not isinstance(env.observation_space, spaces.Box):
            raise ValueError(
                f"env.observation_space: without obs_to_state the observation must be a Box, got {env.observation_space!r}"
            )
        for name, fn in (("obs_to_state", obs_to_state), ("set_state", set_state)):
            if fn is not None and not callable(fn):
                raise ValueError(f"{name}: expected a callable, got {fn!r}")
        if true_model is not None and not (isinstance(true_model, TrueModel) or callable(true_model)):
            raise ValueError(f"true_model: expected a TrueModel or a callable env -> TrueModel, got {true_model!r}")
        self._true_model = true_model
        if not (expose_task is True or expose_task is False or (isinstance(expose_task, str) and expose_task == "auto")):
            raise ValueError(f"expose_task: expected 'auto', True or False, got {expose_task!r}")

        target_vec = as_finite_vector(target, None, "target")
        n, m = target_vec.shape[0], act.shape[0]
        self._n = n
        self._obs_to_state = obs_to_state
        self._set_state = set_state

        names = _names(state_names, n, "x", "state_names", "one per entry of target")
        inames = _names(input_names, m, "u", "input_names", "one per action component")
        P_arr, q_arr = self._state_polytope(n, state_lower, state_upper, P, q)
        H_arr, g_arr = self._input_polytope(m, act, H, g)
        if dt is None:
            dt = getattr(env.unwrapped, "dt", None)
            if dt is None:
                raise ValueError(f"dt: {type(env.unwrapped).__name__} has no attribute 'dt'; pass dt=<seconds>")
        try:
            dt = float(dt)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"dt: expected a positive number of seconds, got {dt!r}") from exc
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: expected a positive number of seconds, got {dt!r}")

        self.default_target = target_vec.copy()
        self._task = Task(P=P_arr, q=q_arr, H=H_arr, g=g_arr, target=self.default_target, dt=dt,
                          state_names=names, input_names=inames,
                          state_units=state_units, input_units=input_units)

        if obs_to_state is not None:
            self.observation_space = spaces.Box(-_OBS_BOUND, _OBS_BOUND, shape=(n,), dtype=np.float64)
        else:
            shape = env.observation_space.shape
            if len(shape) != 1 or shape[0] != n:
                raise ValueError(
                    f"target: the observation (shape {shape}) is the state, so target needs {shape[0] if len(shape) == 1 else '?'} "
                    f"entries, got {n}; or pass obs_to_state"
                )

        self._expose = self._decide_exposure(expose_task)
        self._publish()

    # ------------------------------------------------------------ set-up
    @staticmethod
    def _state_polytope(n, lower, upper, P, q):
        if (P is None) != (q is None):
            raise ValueError("P, q: give both (the polytope P x <= q) or neither")
        if P is not None and (lower is not None or upper is not None):
            raise ValueError("state_lower/state_upper and P/q: give the state set one way, not both")
        if P is not None:
            try:
                P_arr = np.asarray(P, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"P: expected a matrix of numbers, got {P!r}") from exc
            if P_arr.ndim != 2 or P_arr.shape[1] != n or not np.all(np.isfinite(P_arr)):
                raise ValueError(f"P: expected a finite matrix with {n} columns (the state dimension), got {P!r}")
            return P_arr, as_finite_vector(q, P_arr.shape[0], "q")
        lo = np.full(n, -np.inf) if lower is None else _bounds(lower, n, "state_lower")
        hi = np.full(n, np.inf) if upper is None else _bounds(upper, n, "state_upper")
        if np.any(lo > hi):
            raise ValueError(f"state_lower {lo.tolist()} exceeds state_upper {hi.tolist()}")
        return box_polytope(lo, hi)

    @staticmethod
    def _input_polytope(m, act, H, g):
        if (H is None) != (g is None):
            raise ValueError("H, g: give both (the input polytope H u <= g) or neither")
        if H is None:
            low, high = np.asarray(act.low, dtype=float), np.asarray(act.high, dtype=float)
            if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
                raise ValueError(f"H, g: the action box {act!r} is unbounded; pass the input set H u <= g")
            return box_polytope(low, high)
        try:
            H_arr = np.asarray(H, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"H: expected a matrix of numbers, got {H!r}") from exc
        if H_arr.ndim != 2 or H_arr.shape[1] != m or not np.all(np.isfinite(H_arr)):
            raise ValueError(f"H: expected a finite matrix with {m} columns (the action dimension), got {H!r}")
        return H_arr, as_finite_vector(g, H_arr.shape[0], "g")

    def _decide_exposure(self, expose_task) -> bool:
        if expose_task is False:
            return False
        inner = self.env.unwrapped
        own = hasattr(inner, "task") and not getattr(inner, _PUBLISHED_FLAG, False)
        if not own:
            return True
        if expose_task is True:
            raise ValueError(
                f"expose_task: {type(inner).__name__} declares its own task; it cannot be replaced as "
                "env.unwrapped.task (use expose_task='auto' or False and read env.get_wrapper_attr('task'))"
            )
        gym.logger.warn(
            f"TaskWrapper: {type(inner).__name__} declares its own task, so env.unwrapped.task stays the inner "
            "one; the wrapper's task is reached with env.get_wrapper_attr('task')"
        )
        return False

    def _publish(self) -> None:
        if self._expose:
            inner = self.env.unwrapped
            inner.task = self._task
            setattr(inner, _PUBLISHED_FLAG, True)

    # ------------------------------------------------------------------ API
    @property
    def task(self) -> Task:
        """The declared control problem, with the current episode's target."""
        return self._task

    def true_model(self) -> TrueModel | None:
        """The user-given true model (privileged; see the ``true_model`` argument), or ``None``.

        Raises
        ------
        ValueError
            If a callable ``true_model`` returns something other than a
            :class:`~rkmpc_bench.true_model.TrueModel`, or one whose dimensions
            differ from the task's.
        """
        model = self._true_model
        if model is None:
            return None
        if not isinstance(model, TrueModel):
            model = model(self.env)
            if not isinstance(model, TrueModel):
                raise ValueError(f"true_model: the callable returned {model!r}, not a TrueModel")
        if (model.n, model.m) != (self._task.n, self._task.m):
            raise ValueError(f"true_model: model has n={model.n}, m={model.m}; the task has n={self._task.n}, m={self._task.m}")
        return model

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the inner env, then apply ``initial_state`` / ``target`` (see the module docstring).

        Raises
        ------
        ValueError
            On a malformed option, an initial state outside the state set, or
            ``initial_state`` without ``set_state``.
        """
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise ValueError(f"options: expected a dict or None, got {options!r}")
        passed = {k: v for k, v in options.items() if k not in _OPTION_KEYS}
        target = self.default_target
        if "target" in options:
            target = as_finite_vector(options["target"], self._n, "target").copy()
        init = options.get("initial_state")
        x0 = None
        if isinstance(init, str):
            if init != "random":
                raise ValueError(f"initial_state: expected an {self._n}-vector or 'random', got {init!r}")
        elif init is not None:
            if self._set_state is None:
                raise ValueError(
                    f"initial_state: {type(self.env.unwrapped).__name__} cannot be put into a given state "
                    "without set_state=(inner_env, state) -> observation"
                )
            x0 = as_finite_vector(init, self._n, "initial_state")
            viol = self._task.constraint_values(x0)
            if np.any(viol > 0):
                bad = [int(i) for i in np.flatnonzero(viol > 0)]
                raise ValueError(
                    f"initial_state {x0.tolist()} is outside the state constraints (rows {bad} of P x <= q)"
                )

        obs, info = self.env.reset(seed=seed, options=passed or None)
        if x0 is not None:
            obs = self._set_state(self.env, x0.copy())
            if obs is None:
                raise ValueError("set_state: must return the inner env's observation at the new state, got None")
        self._task = self._task.with_target(target)
        self._publish()
        x = self._state_of(obs)
        return self._observation(obs, x), self._info(dict(info), x)

    def step(self, action):
        """Clip ``action`` to the action box, step the inner env, add the info keys.

        Raises
        ------
        ValueError
            If the action is non-finite or of the wrong size.
        """
        act = self.action_space
        raw = as_finite_vector(np.asarray(action, dtype=float).reshape(-1), act.shape[0], "action")
        applied = np.clip(raw, act.low, act.high).astype(np.float64)
        clipped = bool(np.any(applied != raw))
        obs, reward, terminated, truncated, info = self.env.step(applied.astype(act.dtype))
        x = self._state_of(obs)
        info = self._info(dict(info), x)
        info["action_clipped"] = clipped
        info["applied_action"] = applied.copy()
        return self._observation(obs, x), reward, terminated, truncated, info

    # ------------------------------------------------------------ internals
    def _state_of(self, obs) -> np.ndarray:
        x = obs if self._obs_to_state is None else self._obs_to_state(obs)
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if x.shape[0] != self._n:
            raise ValueError(f"obs_to_state: returned {x.shape[0]} entries, the task has {self._n} states")
        return x

    def _observation(self, obs, x: np.ndarray):
        return x.copy() if self._obs_to_state is not None else obs

    def _info(self, info: dict, x: np.ndarray) -> dict:
        for key in INFO_KEYS:
            if key in info:
                info[f"base_{key}"] = info.pop(key)
        finite = bool(np.all(np.isfinite(x)))
        with np.errstate(invalid="ignore", over="ignore"):
            values = np.asarray(self._task.constraint_values(x), dtype=np.float64)
            tracking = float(np.linalg.norm(x - self._task.target)) if finite else np.inf
        violation = (float(values.max()) if values.size else -np.inf) if finite else np.inf
        info.update(constraint_values=values, constraint_violation=violation,
                    cost=1.0 if violation > 0 else 0.0, tracking_error=tracking, state=x.copy())
        return info


def _names(names, size: int, prefix: str, field: str, why: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{prefix}{i}" for i in range(size))
    if isinstance(names, str) or len(names) != size or not all(isinstance(s, str) and s for s in names):
        raise ValueError(f"{field}: expected {size} non-empty names ({why}), got {names!r}")
    if len(set(names)) != size:
        raise ValueError(f"{field}: names must be distinct, got {names!r}")
    return tuple(names)


def _bounds(value, size: int, field: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{field}: expected {size} numbers, got {value!r}") from exc
    if arr.shape != (size,) or np.any(np.isnan(arr)):
        raise ValueError(f"{field}: expected {size} numbers (infinities allowed, NaN not), got {value!r}")
    return arr


# ------------------------------------------------------------ registration

_WRAPPER_ARGS = tuple(p for p in inspect.signature(TaskWrapper.__init__).parameters if p not in ("self", "env"))


def make_wrapped(base_id: str, base_kwargs: dict | None = None, task_kwargs: dict | None = None,
                 task_overrides: dict | None = None, **env_kwargs) -> TaskWrapper:
    """Make ``base_id`` (without its time limit and env checker) and wrap it in a :class:`TaskWrapper`.

    The entry point used by :func:`register_wrapped`. The base env gets
    ``base_kwargs`` updated with ``env_kwargs``; the wrapper gets
    ``task_kwargs`` updated with ``task_overrides``. The two sets are kept
    apart on purpose: names such as ``g`` (Pendulum's gravity, the input
    polytope's offsets) or ``dt`` mean different things to the two.
    """
    wrapper_args = {**(task_kwargs or {}), **(task_overrides or {})}
    for key in wrapper_args:
        if key not in _WRAPPER_ARGS:
            raise ValueError(f"task_overrides: unknown TaskWrapper argument {key!r}; allowed: {list(_WRAPPER_ARGS)}")
    # The wrapped registration's own TimeLimit and checker apply; the base's are not stacked under them.
    base = gym.make(base_id, max_episode_steps=-1, disable_env_checker=True, **{**(base_kwargs or {}), **env_kwargs})
    return TaskWrapper(base, **wrapper_args)


_REGISTERED: dict[str, dict] = {}


def register_wrapped(env_id: str, base_id: str, *, max_episode_steps: int | None = None,
                     base_kwargs: dict | None = None, overwrite: bool = False, **task_kwargs) -> None:
    """Register ``env_id`` with gymnasium: ``base_id`` wrapped in a :class:`TaskWrapper`.

    Parameters
    ----------
    env_id : str
        The new id (e.g. ``"mylab/PendulumRate-v1"``).
    base_id : str
        A registered gymnasium id.
    max_episode_steps : int, optional
        Time limit of the new id; default: the base id's.
    base_kwargs : dict, optional
        Constructor arguments of the base env.
    overwrite : bool
        Replace an existing registration of ``env_id`` made with other arguments.
    **task_kwargs
        :class:`TaskWrapper` arguments (``target`` is required).

    Calling it again with the same arguments does nothing (no gymnasium
    "overriding" warning). ``gym.make(env_id, **kw)`` passes ``kw`` to the
    base env's constructor, except ``task_overrides={...}``, whose entries
    replace the registered :class:`TaskWrapper` arguments (see
    :func:`make_wrapped`).

    Raises
    ------
    ValueError
        On an unknown base id or task argument, a missing target, or an
        ``env_id`` registered differently (without ``overwrite``).
    """
    if base_id not in gym.registry:
        raise ValueError(f"base_id: {base_id!r} is not a registered gymnasium id")
    for key in task_kwargs:
        if key not in _WRAPPER_ARGS:
            raise ValueError(f"register_wrapped: unknown TaskWrapper argument {key!r}; allowed: {list(_WRAPPER_ARGS)}")
    if "target" not in task_kwargs:
        raise ValueError("target: register_wrapped needs the task's target state")
    if max_episode_steps is None:
        max_episode_steps = gym.spec(base_id).max_episode_steps
    kwargs = {"base_id": base_id, "base_kwargs": dict(base_kwargs or {}), "task_kwargs": dict(task_kwargs)}
    record = {"max_episode_steps": max_episode_steps, "kwargs": kwargs}
    if env_id in gym.registry:
        if env_id in _REGISTERED and _same(_REGISTERED[env_id], record):
            return
        if not overwrite:
            raise ValueError(f"env_id: {env_id!r} is already registered with other arguments; pass overwrite=True")
        del gym.registry[env_id]
    gym.register(id=env_id, entry_point=make_wrapped, max_episode_steps=max_episode_steps, kwargs=kwargs)
    _REGISTERED[env_id] = record


def _same(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple, np.ndarray)) or isinstance(b, (list, tuple, np.ndarray)):
        try:
            return bool(np.array_equal(np.asarray(a, dtype=object), np.asarray(b, dtype=object)))
        except Exception:  # noqa: BLE001 - incomparable means different
            return False
    return a is b or a == b


# --------------------------------------------------------------- Pendulum

#: Rate bound ``|thdot| <= 1.5`` rad/s of the registered ``rkmpc_bench/PendulumWrapped-v0``.
PENDULUM_RATE_BOUND = 1.5


def pendulum_obs_to_state(obs) -> np.ndarray:
    """``[cos th, sin th, thdot] -> [th, thdot]`` with ``th = atan2(sin, cos)`` in ``(-pi, pi]``."""
    obs = np.asarray(obs, dtype=np.float64)
    return np.array([np.arctan2(obs[1], obs[0]), obs[2]])


def pendulum_set_state(env: gym.Env, state) -> np.ndarray:
    """Put a ``Pendulum-v1`` into ``state = [th, thdot]``; returns its observation there.

    Gymnasium's pendulum keeps its state in ``env.unwrapped.state``
    (``[th, thdot]``, float64) and observes ``[cos th, sin th, thdot]`` (float32).
    """
    th, thdot = float(state[0]), float(state[1])
    env.unwrapped.state = np.array([th, thdot])
    return np.array([np.cos(th), np.sin(th), thdot], dtype=np.float32)


def pendulum_task_env(rate_bound: float = PENDULUM_RATE_BOUND, task_overrides: dict | None = None,
                      **env_kwargs) -> TaskWrapper:
    """``Pendulum-v1`` with the task ``|thdot| <= rate_bound``, target upright ``[0, 0]``.

    The entry point of ``rkmpc_bench/PendulumWrapped-v0``. ``env_kwargs``
    (e.g. ``g``) go to the pendulum, ``task_overrides`` to the wrapper
    (replacing the defaults below), as in :func:`make_wrapped`.
    """
    try:
        bound = float(rate_bound)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"rate_bound: expected a positive number, got {rate_bound!r}") from exc
    if not (np.isfinite(bound) and bound > 0):
        raise ValueError(f"rate_bound: expected a positive number, got {rate_bound!r}")
    task = {
        "target": [0.0, 0.0],
        "state_lower": [-np.inf, -bound],
        "state_upper": [np.inf, bound],
        "state_names": ("theta", "theta_dot"),
        "input_names": ("torque",),
        "obs_to_state": pendulum_obs_to_state,
        "set_state": pendulum_set_state,
    }
    return make_wrapped("Pendulum-v1", task_kwargs=task, task_overrides=task_overrides, **env_kwargs)
