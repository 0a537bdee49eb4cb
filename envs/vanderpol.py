"""The forced Van der Pol oscillator, the standard benchmark of Koopman MPC papers, as a gymnasium environment.

The module holds one environment, :class:`VanDerPolEnv`. It shares its
machinery (fixed-step RK4 under a zero-order hold, box constraints, reset
options, info keys, uncertainty options, rendering) with the Duffing
oscillator through :class:`rkmpc_bench.envs.duffing.PlanarSystemEnv`.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from rkmpc_bench.validation import finite_scalar

from .duffing import PlanarSystemEnv

__all__ = ["VanDerPolEnv"]

_INF = float("inf")


class VanDerPolEnv(PlanarSystemEnv):
    r"""
    ## Description

    The forced Van der Pol oscillator, with the coefficients of Korda and
    Mezić (2018, Automatica 93, "Linear predictors for nonlinear dynamical
    systems: Koopman operator meets model predictive control", numerical
    examples):

    ```
    dx1/dt = alpha * x2
    dx2/dt = -beta * x1 + mu * x2 - gamma * x1**2 * x2 + u
    ```

    with ``alpha = 2``, ``beta = 0.8``, ``mu = 2``, ``gamma = 10`` by default,
    i.e. ``dx1 = 2 x2``, ``dx2 = -0.8 x1 + 2 x2 - 10 x1^2 x2 + u``. The
    textbook oscillator ``x'' - eps (1 - x^2) x' + x = u`` is
    ``alpha = beta = 1``, ``mu = gamma = eps``.

    With the default coefficients and no input the origin is an unstable
    focus surrounded by a stable limit cycle of amplitude about 0.90 in `x1`
    and 0.94 in `x2`. A constant input `u` has the equilibrium
    `x = [u / beta, 0]` (with the default `|u| <= 1`: `|x1| <= 1.25`), which is
    itself unstable for `x1**2 < mu / gamma` (here `|x1| < 0.447`): holding the
    state near the origin needs feedback. The controller must steer the state
    to a target while keeping `|x2| <= 0.4` (the default state box; `x1` is
    unconstrained) with `|u| <= 1`.

    Koopman MPC papers use this system as their standard example: Korda and
    Mezić (2018) for the prediction comparison of their lifted predictors;
    Zhang, Pan, Scattolini, Yu and Xu (2021, "Robust tube-based model
    predictive control with Koopman operators", arXiv:2108.13011) for their
    tube-based robust Koopman MPC.

    Provenance, as far as published material states it: the coefficients,
    the sampling time 0.01 s with one RK4 step per sample and random inputs
    uniform on `[-1, 1]` are Korda and Mezić's setting, as given in their
    paper and in the publicly available MATLAB code of their examples. In
    that material the Van der Pol oscillator serves the *prediction*
    comparison; their constrained feedback-control example is a bilinear DC
    motor, with `|u| <= 1` and the output (its second state) constrained to
    `[-0.4, 0.4]` (`[-0.6, 0.6]` for a step reference). Carrying `|u| <= 1`
    and the bound 0.4 over to `x2` of the Van der Pol oscillator is this
    suite's choice, not a published Van der Pol setting. Zhang et al.'s
    Van der Pol coefficients and constraints are not reproduced here.

    The environment is a sampled-data system: every `step` holds the input
    constant for ``dt`` seconds (zero-order hold) and integrates the vector
    field with ``substeps`` fixed steps of the classical Runge-Kutta method
    (:func:`rkmpc_bench.envs.duffing.rk4_step`). Bounded uncertainty can be
    switched on by constructor arguments (see *Uncertainty*); it is off by
    default.

    ## Action Space

    The action is an `ndarray` of shape `(1,)` and dtype `float64`, the input
    *normalised* by `max_input`: the applied input is `u = max_input * action`
    (with the default `max_input = 1` the action *is* `u`).

    | Num | Action                            | Min  | Max |
    |-----|-----------------------------------|------|-----|
    | 0   | normalised input `u / max_input`  | -1.0 | 1.0 |

    Actions outside the box are clipped to it (and `info["action_clipped"]` is
    `True`); a non-finite action or one of the wrong shape raises `ValueError`.
    A plain number is accepted as an action of shape `(1,)`.

    ## Observation Space

    The observation is the full state, an `ndarray` of shape `(2,)` and dtype
    `float64` (plus bounded noise if `measurement_noise` is on; the true state
    is always `info["state"]`).

    | Num | Observation    | Min  | Max |
    |-----|----------------|------|-----|
    | 0   | `x1`           | -Inf | Inf |
    | 1   | `x2`           | -Inf | Inf |

    Numerically the box is `[-M, M]` with `M` half the largest float64, so
    that `check_env` does not warn about infinite bounds. The state
    constraints are declared in `task` and may be violated.

    ## Rewards

    *r = -(||x - target||<sup>2</sup> + 0.01 ||a||<sup>2</sup>)* at the true
    state `x` reached by the step and the applied (clipped) action `a`.
    Constraint violation is reported separately in `info["cost"]`.

    ## Starting State

    The constructor's `initial_state`, `[0.5, 0.0]` by default, unless
    `reset(options=...)` says otherwise:

    | Option            | Value                                          | Default (constructor) |
    |-------------------|------------------------------------------------|-----------------------|
    | `"initial_state"` | a 2-vector inside the state box, or `"random"` | `initial_state`       |
    | `"target"`        | a finite 2-vector                              | `target`              |

    `"random"` draws the state uniformly from the state box with
    `np_random`; it needs finite bounds (the default box leaves `x1`
    unbounded: pass e.g. `state_lower=(-1, -0.4), state_upper=(1, 0.4)`).
    Unknown keys, malformed vectors and initial states outside the state box
    raise `ValueError` naming the field.

    ## Episode End

    | Condition                                   | Result                                  |
    |---------------------------------------------|-----------------------------------------|
    | state non-finite, or any `abs(x_i) > 1e6`   | `terminated=True`, `info["termination_reason"]` |
    | state constraint violated                   | nothing: only `info["cost"] = 1.0`      |
    | 500 steps (registered `rkmpc_bench/VanDerPol-v0`, 5 s) | `truncated=True` by `TimeLimit` |

    ## Arguments

    | Argument            | Default           | Meaning                                          |
    |---------------------|-------------------|--------------------------------------------------|
    | `alpha`             | `2.0`             | gain of `x2` in `dx1/dt`                         |
    | `beta`              | `0.8`             | linear stiffness (`-beta x1` in `dx2/dt`)        |
    | `mu`                | `2.0`             | linear (negative) damping (`+mu x2`)             |
    | `gamma`             | `10.0`            | nonlinear damping (`-gamma x1^2 x2`)             |
    | `dt`                | `0.01`            | sampling time in seconds                         |
    | `substeps`          | `1`               | RK4 steps per sampling interval                  |
    | `max_input`         | `1.0`             | input `u` of a unit action                       |
    | `state_lower`       | `(-inf, -0.4)`    | lower corner of the state box (`-inf` allowed)   |
    | `state_upper`       | `(inf, 0.4)`      | upper corner of the state box (`inf` allowed)    |
    | `initial_state`     | `(0.5, 0.0)`      | default initial state, or `"random"`; when not given, checked against the box only when an episode starts from it |
    | `target`            | `(0.0, 0.0)`      | default target state                             |
    | `render_mode`       | `None`            | `None` or `"rgb_array"`                          |
    | `process_noise`     | `None`            | half-widths of uniform noise added to the state after each step |
    | `measurement_noise` | `None`            | half-widths of uniform noise on the observation  |
    | `input_disturbance` | `None`            | `d` added to `u`, or `{"value": d, "start": t0, "end": t1}` |
    | `parameter_drift`   | `None`            | `{"param": "alpha" \| "beta" \| "mu" \| "gamma", "value": p1, "start": t0, "duration": T}` |

    A bad value raises `ValueError` naming the argument (and the key).

    ## Uncertainty

    The same four options as :class:`rkmpc_bench.envs.DuffingEnv` (see its
    *Uncertainty* section and :mod:`rkmpc_bench.envs._uncertainty`): all off
    by default; times in seconds, the value at `t_k = k dt` held over step
    `k`; noises drawn from `np_random` (reproducible under `reset(seed=...)`);
    the input disturbance is in units of `u` (not clipped); the drift moves
    one of `alpha`, `beta`, `mu`, `gamma`. The active options are declared in
    `task.uncertainty`, e.g. `{"measurement_noise": [0.005, 0.005]}`.

    ## Task and info

    `env.unwrapped.task` is a :class:`rkmpc_bench.task.Task`: the state box as
    `P x <= q` (infinite bounds dropped: by default the two rows
    `x2 <= 0.4`, `-x2 <= 0.4`), the action box as `H u <= g`, the current
    episode's `target`, `dt`, `state_names=("x1", "x2")`,
    `input_names=("u",)` and `uncertainty`.

    | `info` key             | Type                 | On          | Meaning                                    |
    |------------------------|----------------------|-------------|--------------------------------------------|
    | `constraint_values`    | `ndarray` (float64)  | reset, step | `P x - q`; entries `> 0` are violated      |
    | `constraint_violation` | `float`              | reset, step | `max(P x - q)`; positive means violated    |
    | `cost`                 | `float`              | reset, step | `1.0` if violated, else `0.0`              |
    | `tracking_error`       | `float`              | reset, step | Euclidean `||x - target||`                 |
    | `state`                | `ndarray` (float64)  | reset, step | the true state `x`                         |
    | `action_clipped`       | `bool`               | step        | whether the action was clipped to the box  |
    | `applied_action`       | `ndarray` (float64)  | step        | the (clipped) action actually applied      |
    | `termination_reason`   | `str`                | step        | only when `terminated` is `True`           |

    ## Rendering

    `"rgb_array"` returns a 200 x 200 RGB `uint8` image of the phase plane:
    the state box (black), the target (green cross) and the state (red dot).

    ## Example

    ```python
    import gymnasium as gym
    import rkmpc_bench  # registers the envs

    env = gym.make("rkmpc_bench/VanDerPol-v0", measurement_noise=0.005)
    obs, info = env.reset(seed=0, options={"initial_state": [0.9, 0.0]})
    ```

    ## Version History

    * v0: Initial version.
    """

    STATE_NAMES = ("x1", "x2")
    INPUT_NAMES = ("u",)
    #: Units (task.json, axis labels): the dimensionless oscillator state and the normalised input.
    STATE_UNITS = ("-", "1/s")
    INPUT_UNITS = ("-",)
    PARAMETERS = ("alpha", "beta", "mu", "gamma")
    INPUT_SCALE_NAME = "max_input"

    def __init__(
        self,
        alpha: float = 2.0,
        beta: float = 0.8,
        mu: float = 2.0,
        gamma: float = 10.0,
        dt: float = 0.01,
        substeps: int = 1,
        max_input: float = 1.0,
        state_lower: Sequence[float] = (-_INF, -0.4),
        state_upper: Sequence[float] = (_INF, 0.4),
        initial_state: Sequence[float] | str | None = None,
        target: Sequence[float] = (0.0, 0.0),
        render_mode: str | None = None,
        process_noise=None,
        measurement_noise=None,
        input_disturbance=None,
        parameter_drift=None,
    ):
        super().__init__()
        self.alpha = finite_scalar(alpha, "alpha")
        self.beta = finite_scalar(beta, "beta")
        self.mu = finite_scalar(mu, "mu")
        self.gamma = finite_scalar(gamma, "gamma")
        self._setup(
            dt=dt,
            substeps=substeps,
            input_scale=max_input,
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

    def _rhs(self, x: np.ndarray, u: np.ndarray, params: tuple[float, ...]) -> np.ndarray:
        """The forced Van der Pol vector field with parameters ``(alpha, beta, mu, gamma)``."""
        alpha, beta, mu, gamma = params
        x1, x2 = x[0], x[1]
        return np.array([alpha * x2, -beta * x1 + mu * x2 - gamma * x1 * x1 * x2 + u[0]], dtype=np.float64)

    def _rhs_casadi(self, x, u, params):
        """:meth:`_rhs` on CasADi symbols (``u`` scalar)."""
        import casadi as ca

        alpha, beta, mu, gamma = params
        return ca.vertcat(alpha * x[1], -beta * x[0] + mu * x[1] - gamma * x[0] * x[0] * x[1] + u)
