"""The forced Duffing oscillator of Sec. IV-A of the paper, as a gymnasium environment.

The module holds the environment, :class:`DuffingEnv`, the integrator it
uses, :func:`rk4_step`, and :class:`PlanarSystemEnv`, the machinery shared
with the other planar oscillators of the suite (``envs/vanderpol.py``):
fixed-step RK4 under a zero-order hold, box state constraints, reset
options, info keys, the bounded uncertainty options of
:mod:`rkmpc_bench.envs._uncertainty` and the phase-plane rendering. Nothing
here keeps state between environments: every instance owns its parameters,
its random number generator and its task.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rkmpc_bench.task import Task, box_polytope
from rkmpc_bench.true_model import TrueModel
from rkmpc_bench.validation import as_finite_vector, box_bounds, finite_scalar, reset_options

from ._uncertainty import Uncertainty

__all__ = ["DuffingEnv", "PlanarSystemEnv", "rk4_step"]

#: Largest magnitude a state component may reach before the episode is ended
#: as diverged.
DIVERGENCE_LIMIT = 1e6

#: Weight of the squared action in the reward.
ACTION_WEIGHT = 0.01

# Half the largest float64: every finite state fits in the observation box,
# and ``Box.sample`` can still draw from it (the full float64 range makes the
# width ``high - low`` overflow).
_OBS_BOUND = np.finfo(np.float64).max / 2.0

_OPTION_KEYS = ("initial_state", "target")

#: ``info["termination_reason"]`` of a step that ends the episode (shared with the vector envs).
REASON_NON_FINITE = "state became non-finite"
REASON_DIVERGED = f"state diverged: |x_i| > {DIVERGENCE_LIMIT:g}"


def rk4_step(
    f: Callable[[np.ndarray, np.ndarray], np.ndarray],
    x: np.ndarray,
    u: np.ndarray,
    h: float,
) -> np.ndarray:
    """Advance ``dx/dt = f(x, u)`` by one classical Runge-Kutta (RK4) step.

    The input ``u`` is held constant over the step (zero-order hold).

    Parameters
    ----------
    f : callable
        Vector field ``f(x, u) -> dx/dt``, returning an array shaped like ``x``.
    x : ndarray
        State at the start of the step.
    u : ndarray
        Input applied during the whole step.
    h : float
        Step length.

    Returns
    -------
    ndarray
        The state after ``h``.
    """
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class PlanarSystemEnv(gym.Env):
    """Base class of the suite's sampled-data planar oscillators (not an env by itself).

    A subclass declares ``STATE_NAMES`` (two names), ``PARAMETERS`` (the names
    of its model-parameter attributes, in the order :meth:`_rhs` takes them),
    ``INPUT_SCALE_NAME`` (its constructor argument for the physical input of a
    unit action), validates its parameters, calls :meth:`_setup` and
    implements :meth:`_rhs`. Everything else (spaces, task, reset options,
    stepping, info keys, the uncertainty options, rendering) lives here and
    is documented in the subclasses' docstrings, which are their manuals.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    STATE_NAMES: tuple[str, str] = ("x1", "x2")
    INPUT_NAMES: tuple[str] = ("u",)
    #: Units of the states and inputs (``None``: not declared); a subclass states its own.
    STATE_UNITS: tuple[str, str] | None = None
    INPUT_UNITS: tuple[str] | None = None
    PARAMETERS: tuple[str, ...] = ()
    INPUT_SCALE_NAME: str = "max_input"
    #: The initial state when the constructor is given none (``initial_state=None``).
    DEFAULT_INITIAL_STATE: tuple[float, float] = (0.5, 0.0)

    # ------------------------------------------------------------ set-up

    def _setup(
        self,
        *,
        dt,
        substeps,
        input_scale,
        state_lower,
        state_upper,
        initial_state,
        target,
        render_mode,
        process_noise=None,
        measurement_noise=None,
        input_disturbance=None,
        parameter_drift=None,
    ) -> None:
        """Validate the common constructor arguments and build spaces and task."""
        self.dt = finite_scalar(dt, "dt")
        if self.dt <= 0:
            raise ValueError(f"dt: sampling time must be positive, got {dt!r}")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps: expected a positive integer, got {substeps!r}")
        self.substeps = int(substeps)
        scale_name = self.INPUT_SCALE_NAME
        scale = finite_scalar(input_scale, scale_name)
        if scale <= 0:
            raise ValueError(f"{scale_name}: expected a positive number, got {input_scale!r}")
        setattr(self, scale_name, scale)  # a plain attribute: ``max_force`` of Duffing, ...

        lower, upper = box_bounds(state_lower, state_upper, 2, "state_lower", "state_upper")
        self.state_lower = lower
        self.state_upper = upper

        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode

        self.uncertainty = Uncertainty(
            n_states=2,
            n_inputs=1,
            dt=self.dt,
            parameters={name: getattr(self, name) for name in self.PARAMETERS},
            process_noise=process_noise,
            measurement_noise=measurement_noise,
            input_disturbance=input_disturbance,
            parameter_drift=parameter_drift,
        )

        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(low=-_OBS_BOUND, high=_OBS_BOUND, shape=(2,), dtype=np.float64)

        P, q = box_polytope(lower, upper)
        H, g = box_polytope([-1.0], [1.0])
        self.default_target = as_finite_vector(target, 2, "target").copy()
        self._task = Task(
            P=P,
            q=q,
            H=H,
            g=g,
            target=self.default_target,
            dt=self.dt,
            state_names=tuple(self.STATE_NAMES),
            input_names=tuple(self.INPUT_NAMES),
            state_units=self.STATE_UNITS,
            input_units=self.INPUT_UNITS,
            uncertainty=self.uncertainty.declared(),
        )
        if initial_state is None:
            # the class default, checked against the box when an episode starts from it: a tightened box is
            # accepted when every reset gives its own initial state
            self.default_initial_state: np.ndarray | str = as_finite_vector(self.DEFAULT_INITIAL_STATE, 2,
                                                                            "initial_state").copy()
        elif isinstance(initial_state, str):
            if initial_state != "random":
                raise ValueError(f"initial_state: expected a 2-vector or 'random', got {initial_state!r}")
            self._check_samplable()
            self.default_initial_state = "random"
        else:
            self.default_initial_state = self._validated_initial_state(initial_state).copy()

        self._state: np.ndarray | None = None
        self._obs: np.ndarray | None = None
        self._step_index = 0
        self._view_lower, self._view_upper = self._view_window()

    def _rhs(self, x: np.ndarray, u: np.ndarray, params: tuple[float, ...]) -> np.ndarray:
        """Vector field ``dx/dt`` at state ``x`` under the physical input ``u`` (shape (1,))."""
        raise NotImplementedError

    def _rhs_casadi(self, x, u, params):
        """:meth:`_rhs` on CasADi symbols (``x`` a 2-vector, ``u`` the physical input, scalar)."""
        raise NotImplementedError

    # ------------------------------------------------------- true model
    def true_model(self) -> TrueModel:
        """The env's exact discrete-time model, for privileged use (oracle, certificates, tube checks).

        A snapshot of the current parameters, input scale, input disturbance
        and drift schedule: control step ``k`` (counted from ``reset``) is
        ``substeps`` RK4 steps of :meth:`_rhs` with the parameters of
        :meth:`parameters` at ``k`` and the physical input
        ``input_scale * clip(action) + disturbance(k)``, as in :meth:`step`,
        which :meth:`TrueModel.step` reproduces to round-off. Process and
        measurement noise are random and not modelled (``unmodelled`` names
        them when they are on). Data-driven controllers never see this.

        Stage parameters ``p_k``: the model parameters (in ``PARAMETERS``
        order), then the input disturbance (physical units, 0 when off).
        """
        scale = float(getattr(self, self.INPUT_SCALE_NAME))
        nominal = tuple(float(getattr(self, name)) for name in self.PARAMETERS)
        unc = self.uncertainty
        drift = unc.drift
        n_par = len(self.PARAMETERS)
        drift_index = self.PARAMETERS.index(drift["param"]) if drift is not None else None
        h = self.dt / self.substeps
        rhs, rhs_casadi = self._rhs, self._rhs_casadi

        def stage_parameters(k: int) -> np.ndarray:
            params = list(nominal)
            if drift_index is not None:
                params[drift_index] = unc.parameter(drift["param"], k)
            d = unc.disturbance(k)
            return np.array(params + [0.0 if d is None else float(d[0])], dtype=np.float64)

        def substep(x, u, p):
            params = tuple(float(v) for v in p[:n_par])
            force = scale * u
            if p[n_par] != 0.0:
                force = force + p[n_par]
            return rk4_step(lambda z, f: rhs(z, f, params), x, force, h)

        def substep_casadi(x, u, p):
            params = tuple(p[i] for i in range(n_par))
            force = scale * u[0] + p[n_par]
            return rk4_step(lambda z, f: rhs_casadi(z, f, params), x, force, h)

        unmodelled = tuple(name for name in ("process_noise", "measurement_noise") if getattr(unc, name) is not None)
        return TrueModel(
            n=2, m=1, dt=self.dt, substeps=self.substeps, substep=substep, substep_casadi=substep_casadi,
            stage_parameters=stage_parameters, action_low=self.action_space.low.astype(np.float64),
            action_high=self.action_space.high.astype(np.float64), unmodelled=unmodelled, exact=True,
            name=f"{type(self).__name__}: RK4, {self.substeps} substeps of {h:g} s",
            info={"parameters": dict(zip(self.PARAMETERS, nominal)), "input_scale": scale},
        )

    # ------------------------------------------------------------------ API

    @property
    def task(self) -> Task:
        """The control problem declared to controllers, with the current episode's target."""
        return self._task

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        Parameters
        ----------
        seed : int, optional
            Seed of ``self.np_random`` (used by ``initial_state="random"`` and
            by the noise options).
        options : dict, optional
            ``"initial_state"``: a 2-vector inside the state box or ``"random"``;
            ``"target"``: a finite 2-vector. Missing keys take the constructor's
            defaults.

        Returns
        -------
        observation : ndarray, shape (2,), float64
            The state, plus measurement noise if that option is on.
        info : dict
            ``constraint_values``, ``constraint_violation``, ``cost``,
            ``tracking_error`` and ``state`` (the true state).

        Raises
        ------
        ValueError
            On an unknown option key, a malformed value or an initial state
            outside the state box.
        """
        super().reset(seed=seed)
        target, state = self._episode_start(options)
        if state is None:
            state = self._draw_initial_state(self.np_random)

        self._task = self._task.with_target(target)
        self._state = np.array(state, dtype=np.float64)
        self._step_index = 0
        self._obs = self.uncertainty.measure(self._state, self.np_random)
        return self._observation(), self._state_info(self._state)

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for ``dt`` seconds.

        Parameters
        ----------
        action : array_like, shape (1,)
            Normalised input; clipped to ``[-1, 1]``.

        Returns
        -------
        observation : ndarray, shape (2,), float64
            The new state, plus measurement noise if that option is on.
        reward : float
            ``-(||x - target||^2 + 0.01 ||u||^2)`` at the new (true) state ``x``
            and the applied action ``u``.
        terminated : bool
            ``True`` only if the state became non-finite or left ``|x_i| <= 1e6``.
        truncated : bool
            Always ``False`` (time limits belong to ``TimeLimit``).
        info : dict
            See the class docstring.

        Raises
        ------
        ValueError
            If the action is non-finite or not of shape ``(1,)``.
        RuntimeError
            If called before :meth:`reset`.
        """
        if self._state is None:
            raise RuntimeError(f"{type(self).__name__}.step called before reset()")
        raw = as_finite_vector(action, 1, "action")
        applied = np.clip(raw, self.action_space.low, self.action_space.high).astype(np.float64)
        clipped = bool(np.any(applied != raw))

        k = self._step_index
        unc = self.uncertainty
        force = getattr(self, self.INPUT_SCALE_NAME) * applied
        disturbance = unc.disturbance(k)
        if disturbance is not None:
            force = force + disturbance
        params = self._parameters_at(k)
        with np.errstate(over="ignore", invalid="ignore"):
            x = self._integrate(self._state, force, params)
            noise = unc.sample_process_noise(self.np_random)
            if noise is not None:
                x = x + noise
        self._state = np.asarray(x, dtype=np.float64)
        self._step_index = k + 1
        self._obs = unc.measure(self._state, self.np_random)

        info = self._state_info(self._state)
        info["action_clipped"] = clipped
        info["applied_action"] = applied.copy()

        terminated = False
        if not np.all(np.isfinite(self._state)):
            terminated = True
            info["termination_reason"] = REASON_NON_FINITE
        elif np.max(np.abs(self._state)) > DIVERGENCE_LIMIT:
            terminated = True
            info["termination_reason"] = REASON_DIVERGED

        if np.all(np.isfinite(self._state)):
            err = self._state - self._task.target
            with np.errstate(over="ignore"):  # a huge finite state gives -inf, quietly
                reward = -(float(err @ err) + ACTION_WEIGHT * float(applied @ applied))
        else:
            reward = -np.inf
        return self._observation(), float(reward), terminated, False, info

    def parameters(self, step: int | None = None) -> dict[str, float]:
        """Model parameters used during step ``step`` (default: the next step), drift included."""
        k = self._step_index if step is None else int(step)
        return dict(zip(self.PARAMETERS, self._parameters_at(k)))

    def render(self) -> np.ndarray | None:
        """Draw the phase plane (``render_mode="rgb_array"``).

        Returns
        -------
        ndarray or None
            A ``(200, 200, 3)`` ``uint8`` image, or ``None`` without a render mode.
        """
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Pass render_mode="rgb_array" to the constructor (or gym.make).'
            )
            return None
        return self._draw_frame(self._state, self._task.target)

    def close(self) -> None:
        """Nothing to release; safe to call repeatedly."""

    # ------------------------------------------------------------ internals

    def _integrate(self, x: np.ndarray, force: np.ndarray, params: tuple) -> np.ndarray:
        """The state one sampling interval after ``x``: ``substeps`` RK4 steps of :meth:`_rhs`.

        Batched as it stands: ``x`` of shape ``(2,)`` or ``(2, n)`` (one column
        per env), ``force`` (the physical input, held) of shape ``(1,)`` or
        ``(1, n)``, and ``params`` numbers or ``(n,)`` arrays. Every operation
        is elementwise, so a column of a batch is computed as the single state
        would be (up to how numpy rounds a power of an array and of a scalar).
        """
        rhs = self._rhs

        def field(z, u):
            return rhs(z, u, params)

        h = self.dt / self.substeps
        for _ in range(self.substeps):
            x = rk4_step(field, x, force, h)
        return x

    def _episode_start(self, options: dict[str, Any] | None) -> tuple[np.ndarray, np.ndarray | None]:
        """Validated reset options: the episode's target and initial state (``None``: to be drawn at random).

        Raises
        ------
        ValueError
            On an unknown option key, a malformed value or an initial state
            outside the state box.
        """
        options = reset_options(options, _OPTION_KEYS)

        if "target" in options:
            # A copy: the Task freezes the array it is given, which must not be the caller's.
            target = as_finite_vector(options["target"], 2, "target").copy()
        else:
            target = self.default_target
        init = options.get("initial_state", self.default_initial_state)
        if isinstance(init, str):
            if init != "random":
                raise ValueError(f"initial_state: expected a 2-vector or 'random', got {init!r}")
            self._check_samplable()
            return target, None
        return target, self._validated_initial_state(init)

    def _draw_initial_state(self, rng: np.random.Generator) -> np.ndarray:
        """An initial state drawn uniformly from the (finite) state box with ``rng``."""
        return rng.uniform(self.state_lower, self.state_upper).astype(np.float64)

    def _parameters_at(self, step: int) -> tuple[float, ...]:
        params = [getattr(self, name) for name in self.PARAMETERS]
        drift = self.uncertainty.drift
        if drift is not None:
            i = self.PARAMETERS.index(drift["param"])
            params[i] = self.uncertainty.parameter(drift["param"], step)
        return tuple(params)

    def _observation(self) -> np.ndarray:
        return np.array(self._obs, dtype=self.observation_space.dtype, copy=True)

    def _state_info(self, x: np.ndarray) -> dict[str, Any]:
        finite = bool(np.all(np.isfinite(x)))
        with np.errstate(invalid="ignore", over="ignore"):
            values = np.asarray(self._task.constraint_values(x), dtype=np.float64)
            tracking = float(np.linalg.norm(x - self._task.target)) if finite else np.inf
        if finite:
            violation = float(values.max()) if values.size else -np.inf
        else:
            violation = np.inf
        return {
            "constraint_values": values,
            "constraint_violation": violation,
            "cost": 1.0 if violation > 0 else 0.0,
            "tracking_error": tracking,
            "state": np.array(x, dtype=np.float64, copy=True),
        }

    def _validated_initial_state(self, value) -> np.ndarray:
        x = as_finite_vector(value, 2, "initial_state")
        names = self._task.state_names
        problems = []
        for i, name in enumerate(names):
            if x[i] < self.state_lower[i]:
                problems.append(f"{name} = {x[i]:g} < lower bound {self.state_lower[i]:g}")
            if x[i] > self.state_upper[i]:
                problems.append(f"{name} = {x[i]:g} > upper bound {self.state_upper[i]:g}")
        if problems:
            raise ValueError(
                f"initial_state {x.tolist()} is outside the state constraints: " + "; ".join(problems)
            )
        return x

    def _check_samplable(self) -> None:
        if not (np.all(np.isfinite(self.state_lower)) and np.all(np.isfinite(self.state_upper))):
            raise ValueError(
                "initial_state: 'random' samples the state box uniformly and needs finite bounds, got "
                f"state_lower={self.state_lower.tolist()}, state_upper={self.state_upper.tolist()}"
            )

    # -------------------------------------------------------------- drawing

    _FRAME = 200

    def _view_window(self) -> tuple[np.ndarray, np.ndarray]:
        """Phase-plane window: the state box (or +-5 where unbounded) plus a 15 % margin."""
        lower, upper = self.state_lower, self.state_upper
        lo = np.where(np.isfinite(lower), lower, np.where(np.isfinite(upper), upper - 10.0, -5.0))
        hi = np.where(np.isfinite(upper), upper, np.where(np.isfinite(lower), lower + 10.0, 5.0))
        margin = 0.15 * (hi - lo)
        return lo - margin, hi + margin

    def _to_pixel(self, point: np.ndarray) -> tuple[int, int]:
        """(row, column) of a phase-plane point, clamped to the frame."""
        n = self._FRAME - 1
        lo, hi = self._view_lower, self._view_upper
        col = (point[0] - lo[0]) / (hi[0] - lo[0]) * n
        row = (hi[1] - point[1]) / (hi[1] - lo[1]) * n
        return int(np.clip(round(row), 0, n)), int(np.clip(round(col), 0, n))

    def _draw_frame(self, state: np.ndarray | None, target: np.ndarray) -> np.ndarray:
        """The phase-plane image of ``state`` (``None``: not drawn) and ``target``."""
        size = self._FRAME
        img = np.full((size, size, 3), 255, dtype=np.uint8)
        lo_v, hi_v = self._view_lower, self._view_upper

        # Axes through the origin, light grey.
        r0, c0 = self._to_pixel(np.zeros(2))
        if lo_v[1] <= 0.0 <= hi_v[1]:
            img[r0, :] = (200, 200, 200)
        if lo_v[0] <= 0.0 <= hi_v[0]:
            img[:, c0] = (200, 200, 200)

        # State box: each finite edge, spanning the box (or the window) along the other axis.
        x_lo = self.state_lower[0] if np.isfinite(self.state_lower[0]) else lo_v[0]
        x_hi = self.state_upper[0] if np.isfinite(self.state_upper[0]) else hi_v[0]
        y_lo = self.state_lower[1] if np.isfinite(self.state_lower[1]) else lo_v[1]
        y_hi = self.state_upper[1] if np.isfinite(self.state_upper[1]) else hi_v[1]
        top, left = self._to_pixel(np.array([x_lo, y_hi]))
        bottom, right = self._to_pixel(np.array([x_hi, y_lo]))
        black = (0, 0, 0)
        if np.isfinite(self.state_upper[1]):
            img[top, left : right + 1] = black
        if np.isfinite(self.state_lower[1]):
            img[bottom, left : right + 1] = black
        if np.isfinite(self.state_lower[0]):
            img[top : bottom + 1, left] = black
        if np.isfinite(self.state_upper[0]):
            img[top : bottom + 1, right] = black

        # Target: green cross.
        tr, tc = self._to_pixel(target)
        img[max(tr - 5, 0) : tr + 6, tc] = (0, 160, 0)
        img[tr, max(tc - 5, 0) : tc + 6] = (0, 160, 0)

        # State: red dot of radius 4.
        if state is not None and np.all(np.isfinite(state)):
            sr, sc = self._to_pixel(state)
            rows, cols = np.ogrid[:size, :size]
            img[(rows - sr) ** 2 + (cols - sc) ** 2 <= 16] = (220, 0, 0)
        return img


class DuffingEnv(PlanarSystemEnv):
    r"""
    ## Description

    The forced Duffing oscillator, the first benchmark of the Robust Koopman MPC
    paper (Sec. IV-A, eq. (20)). A unit mass moves in the double-well (for the
    default parameters) potential of a nonlinear spring, with linear damping
    and an external force ``F`` as the control input:

    ```
    dx_p/dt = y_p
    dy_p/dt = a * x_p + b * x_p**3 + d * y_p + F
    ```

    with ``a = 1``, ``b = -1``, ``d = -0.5`` by default (the paper's values).
    The controller must steer the state ``x = [x_p, y_p]`` to a target while
    keeping it inside the box ``state_lower <= x <= state_upper`` (the paper
    uses ``-3 <= x_i <= 0.75``). The default episode is the paper's first case:
    from ``[0.5, 0]`` to the target ``[-1.25, 0]``; its second case is reached
    with ``reset(options={"initial_state": [-0.5, -2], "target": [0, 0]})``.

    The environment is a sampled-data system: every `step` holds the force
    constant for ``dt`` seconds (zero-order hold) and integrates eq. (20) with
    ``substeps`` fixed steps of the classical Runge-Kutta method
    (:func:`rk4_step`).

    Bounded uncertainty (process noise, measurement noise, an input
    disturbance, a parameter drift) can be switched on by constructor
    arguments (see *Uncertainty*); all of it is off by default, and the
    default environment is exactly the paper's.

    ## Action Space

    The action is an `ndarray` of shape `(1,)` and dtype `float64`, the force
    *normalised* by `max_force`: the applied force is `F = max_force * action`.
    The box is symmetric and normalised, as gymnasium's `check_env`
    recommends; the task's input polytope is expressed in these units.

    | Num | Action                           | Min  | Max |
    |-----|----------------------------------|------|-----|
    | 0   | normalised force `F / max_force` | -1.0 | 1.0 |

    Actions outside the box are clipped to it (and `info["action_clipped"]` is
    `True`); a non-finite action or one of the wrong shape raises `ValueError`.
    A plain number is accepted as an action of shape `(1,)`.

    ## Observation Space

    The observation is the full state, an `ndarray` of shape `(2,)` and dtype
    `float64` (plus bounded noise if `measurement_noise` is on; the true state
    is always `info["state"]`). The dtype is deliberately double precision: data-driven models
    (Koopman/Hankel liftings, Lipschitz estimates) are fitted on these values.

    | Num | Observation              | Min  | Max |
    |-----|--------------------------|------|-----|
    | 0   | position `x_p`           | -Inf | Inf |
    | 1   | velocity `y_p`           | -Inf | Inf |

    The state is unbounded. Numerically the box is `[-M, M]` with `M` half the
    largest float64 (about `9e307`) rather than `[-inf, inf]`, so that
    `check_env` does not warn about infinite bounds; it holds every finite
    state. The state constraints are *not* the observation bounds: they are
    declared in `task` and may be violated.

    ## Rewards

    Evaluated at the state `x` reached by the step and the applied (clipped)
    action `u`:

    *r = -(||x - target||<sup>2</sup> + 0.01 ||u||<sup>2</sup>)*

    `x` is the true state, also under measurement noise.

    The maximum reward is zero (at the target with no force). Constraint
    violation is not part of the reward; it is reported as a separate cost
    signal in `info["cost"]` (safe-RL convention).

    ## Starting State

    The constructor's `initial_state`, `[0.5, 0.0]` by default, unless
    `reset(options=...)` says otherwise:

    | Option            | Value                                       | Default (constructor) |
    |-------------------|---------------------------------------------|-----------------------|
    | `"initial_state"` | a 2-vector inside the state box, or `"random"` | `initial_state`     |
    | `"target"`        | a finite 2-vector                           | `target`              |

    `"random"` draws the state uniformly from the state box with the
    environment's `np_random` (so it is reproducible under `reset(seed=...)`);
    it needs finite bounds. An option applies to that episode only. Unknown
    keys, non-finite or wrongly sized vectors, and initial states outside the
    state box raise `ValueError` naming the offending field.

    ## Episode End

    | Condition                                   | Result                                  |
    |---------------------------------------------|-----------------------------------------|
    | state non-finite, or any `abs(x_i) > 1e6`   | `terminated=True`, `info["termination_reason"]` |
    | state constraint violated                   | nothing: only `info["cost"] = 1.0`      |
    | 200 steps (registered `rkmpc_bench/Duffing-v0`) | `truncated=True` by `TimeLimit`     |

    The environment itself never truncates. After a non-finite state the
    observation is non-finite (and so outside the observation space) and the
    reward is `-inf`; this cannot happen with the default parameters, whose
    cubic spring is restoring.

    ## Arguments

    | Argument        | Default          | Meaning                                                  |
    |-----------------|------------------|----------------------------------------------------------|
    | `a`             | `1.0`            | linear stiffness coefficient of eq. (20)                 |
    | `b`             | `-1.0`           | cubic stiffness coefficient                              |
    | `d`             | `-0.5`           | damping coefficient (negative damps)                     |
    | `dt`            | `0.1`            | sampling time in seconds                                 |
    | `substeps`      | `10`             | RK4 steps per sampling interval                          |
    | `max_force`     | `5.0`            | force of a unit action (newton-equivalent: the mass is 1, so the force is an acceleration in units of the state per s<sup>2</sup>) |
    | `state_lower`   | `(-3.0, -3.0)`   | lower corner of the state box (`-inf` allowed)           |
    | `state_upper`   | `(0.75, 0.75)`   | upper corner of the state box (`inf` allowed)            |
    | `initial_state` | `(0.5, 0.0)`     | default initial state, or `"random"`; when not given, checked against the box only when an episode starts from it |
    | `target`        | `(-1.25, 0.0)`   | default target state                                     |
    | `render_mode`   | `None`           | `None` or `"rgb_array"`                                  |
    | `process_noise`     | `None` | half-widths `[w_x, w_y]` (or one number) of additive uniform noise on the state after every step |
    | `measurement_noise` | `None` | half-widths `[v_x, v_y]` (or one number) of additive uniform noise on the observation |
    | `input_disturbance` | `None` | a force `d` added to `F` from t = 0, or `{"value": d, "start": t0, "end": t1}` |
    | `parameter_drift`   | `None` | `{"param": "a" \| "b" \| "d", "value": p1, "start": t0, "duration": T}` |

    A bad value of any argument raises `ValueError` naming the argument (and
    the key, for the mappings).

    ## Uncertainty

    All four options are off (`None`) by default; with every option off the
    environment draws no random number and its trajectories are those of the
    noise-free eq. (20), bit for bit. Times are in seconds; step `k` (the
    `k`-th `step` after `reset`, from 0) covers `[k dt, (k+1) dt)` and uses
    the values at `t_k = k dt`, held over the interval.

    | Option              | Value                                                   | Effect |
    |---------------------|---------------------------------------------------------|--------|
    | `process_noise`     | `w` (number or 2-vector, `>= 0`)                        | after each step the state gets `w_k ~ U[-w, w]` (i.i.d. per component and step) added |
    | `measurement_noise` | `v` (number or 2-vector, `>= 0`)                        | each observation (reset and step) is `x + v_k`, `v_k ~ U[-v, v]`; the dynamics, reward, cost, constraint values and `info["state"]` use the true `x` |
    | `input_disturbance` | `d`, or `{"value": d, "start": t0 = 0, "end": t1 = never}` | `F = max_force * action + d` while `t0 <= t_k < t1`; `d` is a *force* (divide by `max_force` for action units) and is not clipped |
    | `parameter_drift`   | `{"param": p, "value": p1, "start": t0 = 0, "duration": T = 0}` | parameter `p` (`a`, `b` or `d`) jumps from its constructor value `p0` to `p1` at `t0` (`T = 0`), or ramps linearly, `p0 + (p1 - p0) clip((t_k - t0) / T, 0, 1)` |

    The noises are drawn from the environment's `np_random`, so
    `reset(seed=...)` reproduces them (per step: process noise first, then the
    measurement noise of the new observation). A noise of half-width zero
    everywhere, or a zero disturbance, counts as off.

    The active options are declared to controllers in `task.uncertainty`
    (only the active ones; an empty dict when none is), e.g.

    ```python
    env = gym.make("rkmpc_bench/Duffing-v0", process_noise=[0.01, 0.02],
                   parameter_drift={"param": "d", "value": -0.2, "start": 3.0})
    env.unwrapped.task.uncertainty
    # {"process_noise": [0.01, 0.02],
    #  "parameter_drift": {"param": "d", "nominal": -0.5, "value": -0.2, "start": 3.0, "duration": 0.0}}
    ```

    `env.unwrapped.parameters(k)` returns the parameter values of step `k`.

    ```python
    import gymnasium as gym
    import rkmpc_bench.envs

    rkmpc_bench.envs.register_envs()
    env = gym.make("rkmpc_bench/Duffing-v0", d=-0.2, max_force=1.0)
    ```

    ## Task and info

    `env.unwrapped.task` is a :class:`rkmpc_bench.task.Task`: the state box as
    `P x <= q` (rows from `box_polytope(state_lower, state_upper)`), the action
    box as `H u <= g` (`box_polytope([-1], [1])`), the current episode's
    `target`, `dt`, `state_names=("x_p", "y_p")`, `input_names=("u",)` and
    `uncertainty` (the active uncertainty options, see above).

    | `info` key             | Type                 | On          | Meaning                                    |
    |------------------------|----------------------|-------------|--------------------------------------------|
    | `constraint_values`    | `ndarray` (float64)  | reset, step | `P x - q`; entries `> 0` are violated      |
    | `constraint_violation` | `float`              | reset, step | `max(P x - q)`; positive means violated    |
    | `cost`                 | `float`              | reset, step | `1.0` if violated, else `0.0`              |
    | `tracking_error`       | `float`              | reset, step | Euclidean `||x - target||`                 |
    | `state`                | `ndarray` (float64)  | reset, step | the true state `x` (equal to the observation without measurement noise) |
    | `action_clipped`       | `bool`               | step        | whether the action was clipped to the box  |
    | `applied_action`       | `ndarray` (float64)  | step        | the (clipped) action actually applied      |
    | `termination_reason`   | `str`                | step        | only when `terminated` is `True`           |

    A state on the boundary of the box satisfies the constraints. For a
    non-finite state `constraint_violation` and `tracking_error` are `inf`.

    ## Rendering

    `"rgb_array"` returns a 200 x 200 RGB `uint8` image of the phase plane:
    the state box (black), the target (green cross) and the state (red dot).

    ## Version History

    * v0: Initial version. The uncertainty options and `info["state"]` were
      added later without changing the default dynamics.
    """

    STATE_NAMES = ("x_p", "y_p")
    INPUT_NAMES = ("u",)
    #: Units (task.json, axis labels): a dimensionless position, its rate per second, the normalised force.
    STATE_UNITS = ("-", "1/s")
    INPUT_UNITS = ("-",)
    PARAMETERS = ("a", "b", "d")
    INPUT_SCALE_NAME = "max_force"

    def __init__(
        self,
        a: float = 1.0,
        b: float = -1.0,
        d: float = -0.5,
        dt: float = 0.1,
        substeps: int = 10,
        max_force: float = 5.0,
        state_lower: Sequence[float] = (-3.0, -3.0),
        state_upper: Sequence[float] = (0.75, 0.75),
        initial_state: Sequence[float] | str | None = None,
        target: Sequence[float] = (-1.25, 0.0),
        render_mode: str | None = None,
        process_noise=None,
        measurement_noise=None,
        input_disturbance=None,
        parameter_drift=None,
    ):
        super().__init__()
        self.a = finite_scalar(a, "a")
        self.b = finite_scalar(b, "b")
        self.d = finite_scalar(d, "d")
        self._setup(
            dt=dt,
            substeps=substeps,
            input_scale=max_force,
            state_lower=state_lower,
            state_upper=state_upper,
            initial_state=initial_state,
            target=target,
            render_mode=render_mode,
            process_noise=process_noise,
            measurement_noise=measurement_noise,
            input_disturbance=input_disturbance,
            parameter_drift=parameter_drift,
        )

    def _rhs(self, x: np.ndarray, force: np.ndarray, params: tuple[float, ...]) -> np.ndarray:
        """Right-hand side of eq. (20) with parameters ``(a, b, d)`` and the physical force ``force``."""
        a, b, d = params
        xp, yp = x[0], x[1]
        return np.array([yp, a * xp + b * xp**3 + d * yp + force[0]], dtype=np.float64)

    def _rhs_casadi(self, x, force, params):
        """:meth:`_rhs` on CasADi symbols (``force`` scalar)."""
        import casadi as ca

        a, b, d = params
        return ca.vertcat(x[1], a * x[0] + b * x[0] ** 3 + d * x[1] + force)

    def _vector_field(self, x: np.ndarray, force: np.ndarray) -> np.ndarray:
        """Right-hand side of eq. (20) with the constructor's parameters."""
        return self._rhs(x, force, (self.a, self.b, self.d))


