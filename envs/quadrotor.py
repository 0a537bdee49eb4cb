"""A Crazyflie 2.x quadrotor in pybullet, the second benchmark of the paper (Sec. IV-B).

The module holds one environment, :class:`QuadrotorEnv`, and re-exports the
published vehicle parameters it simulates, module constants of
:mod:`rkmpc_bench.envs.crazyflie`. Every instance owns its
own pybullet physics server (``DIRECT`` mode, no GUI), so several environments
can live in one process without seeing each other.

pybullet is an optional dependency of the suite: importing this module without
it raises an ``ImportError`` that says how to install it.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rkmpc_bench.task import Task, box_polytope
from rkmpc_bench.true_model import TrueModel
from rkmpc_bench.validation import as_finite_vector, box_bounds, finite_scalar, reset_options

from .crazyflie import (ARM, GRAVITY, HOVER_RPM, INERTIA, KF, KM, MASS, MAX_RPM, ROTOR_POSITIONS, STATE_NAMES,
                        THRUST_TO_WEIGHT, YAW_SIGNS)

try:
    import pybullet as _pb
except ImportError as exc:  # pragma: no cover - depends on the installation
    raise ImportError(
        "rkmpc_bench.envs.quadrotor needs pybullet: install it with `pip install pybullet`"
    ) from exc

__all__ = [
    "QuadrotorEnv",
    "GRAVITY",
    "MASS",
    "ARM",
    "KF",
    "KM",
    "INERTIA",
    "THRUST_TO_WEIGHT",
    "HOVER_RPM",
    "MAX_RPM",
    "ROTOR_POSITIONS",
    "YAW_SIGNS",
    "URDF_PATH",
]

# --------------------------------------------------------------- parameters
#
# The Crazyflie 2.x parameters (GRAVITY ... YAW_SIGNS, with their sources) are
# defined in rkmpc_bench.envs.crazyflie, which needs no pybullet, so that the
# PID controller shares them; they are imported above and re-exported here.

#: The vehicle's URDF (a single rigid link; its mass and inertia are
#: overwritten with the constants above when it is loaded).
URDF_PATH = Path(__file__).resolve().parent / "assets" / "crazyflie2x.urdf"

# ---------------------------------------------------------- env constants

#: An episode ends when any position component exceeds this magnitude (m).
POSITION_LIMIT = 1e4

#: Weights of the reward's quadratic tracking cost: position (1/m^2), Euler
#: angles (1/rad^2), linear velocity (s^2/m^2), angular velocity (s^2/rad^2),
#: and of the squared normalised action.
POSITION_WEIGHT = 1.0
ANGLE_WEIGHT = 0.1
VELOCITY_WEIGHT = 0.1
RATE_WEIGHT = 0.01
ACTION_WEIGHT = 0.01

# pybullet clamps every base velocity component to 100 (m/s, rad/s) unless told
# otherwise; a tumbling drone spins faster than that, so the clamp is lifted to
# a bound nothing in an episode reaches.
_MAX_BASE_VELOCITY = 1e6

# Half the largest float32 stands for "unbounded": far above any state of an
# episode (positions end it at 1e4 m), and Box.sample still works (the width
# high - low does not overflow).
_OBS_BOUND = np.float32(np.finfo(np.float32).max / 2.0)
# The float32 rounding of pi lies above pi: any angle in [-pi, pi] cast to
# float32 stays inside [-_PI32, _PI32].
_PI32 = np.float32(math.pi)

_INPUT_NAMES = ("m1", "m2", "m3", "m4")
#: Units of the state and of the normalised motor commands (task.json, axis labels).
_STATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
_INPUT_UNITS = ("-", "-", "-", "-")
_OPTION_KEYS = ("initial_state", "initial_position", "target", "target_position")
_TWO_PI = 2.0 * math.pi

# ------------------------------------------------- true model (privileged)
#
# Everything the rigid-body model needs comes from the constants above; nothing
# here is a second set of vehicle parameters.

#: Names of the true model's stage parameters, in order (units: kg, m/s^2,
#: kg m^2 x 3, m, N/rpm^2, N m/rpm^2), and their values: the env's constants.
_MODEL_PARAMETER_NAMES = ("mass", "gravity", "ixx", "iyy", "izz", "arm", "kf", "km")
_MODEL_PARAMETERS = (MASS, GRAVITY, *INERTIA, ARM, KF, KM)

# Rotor centres over the arm length (body x, y), from ROTOR_POSITIONS: the
# model scales them by its ``arm`` parameter.
_ROTOR_DIRECTIONS = tuple((px / ARM, py / ARM) for px, py, _ in ROTOR_POSITIONS)

# Bullet caps the rotation of a body in one step at this angle (rad):
# ANGULAR_MOTION_THRESHOLD = 0.5 * SIMD_HALF_PI in btMultiBody.
_BULLET_MAX_STEP_ROTATION = 0.25 * math.pi

# Taylor coefficients, in s = theta^2, of sin(theta)/theta = sum (-s)^n / (2n+1)!
# and (1 - cos(theta))/theta^2 = sum (-s)^n / (2n+2)!, n = 0..9: the
# exponential map of a rotation vector without a square root (smooth at zero
# rotation, so CasADi derivatives stay finite at hover). Truncation error below
# 1e-19 for theta <= pi/4 (the most Bullet turns a body in one step) and below
# 1e-12 for theta <= 2.5 rad.
_SINC_COEFFS = tuple((-1.0) ** n / math.factorial(2 * n + 1) for n in range(10))
_COSC_COEFFS = tuple((-1.0) ** n / math.factorial(2 * n + 2) for n in range(10))


class QuadrotorEnv(gym.Env):
    r"""
    ## Description

    A Crazyflie 2.x nano quadrotor (27 g, X configuration) simulated with
    pybullet, the waypoint-regulation benchmark of the Robust Koopman MPC
    paper (Sec. IV-B). The controller must fly the drone from hover at
    `(0, 0, 60)` m to hover at the target `(5, 5, 70)` m while keeping it in
    the operating region `-10 <= x, y <= 10`, `10 <= z <= 200` (m).

    The vehicle is a single rigid body with the published Crazyflie 2.x mass
    and inertia (module constants `MASS`, `INERTIA`; the URDF
    `assets/crazyflie2x.urdf`). At every physics step each rotor's thrust
    `KF * rpm_i**2` is applied along the body z axis at the rotor's position
    (`applyExternalForce` in the link frame) and the rotors' reaction torque
    `KM * sum_i s_i rpm_i**2` about the body z axis (`applyExternalTorque` in
    the link frame; `s_i` in the motor table). Gravity is `-9.81` m/s<sup>2</sup>
    along world z (`GRAVITY`). pybullet's default linear and angular damping
    is switched off, and so is its clamp of body velocities at 100 m/s and
    100 rad/s. There is **no aerodynamic drag, no ground effect, no
    downwash, no motor dynamics** (rotor speeds follow the command at once)
    and nothing to collide with: the world holds only the drone (plus, when
    rendering, visual-only markers).

    The environment is a sampled-data system: `step` holds the motor command
    for one control period `t_s = 1 / control_hz` (0.05 s by default) and
    advances pybullet `physics_hz / control_hz` fixed steps of
    `1 / physics_hz` (12 steps of 1/240 s by default).

    ## Action Space

    The action is an `ndarray` of shape `(4,)` and dtype `float64`: the four
    motor commands, *normalised* about hover. Motor `i` turns at

    ```
    rpm_i = clip(HOVER_RPM * (1 + authority * a_i), 0, MAX_RPM)
    ```

    so `a = 0` hovers (`HOVER_RPM` = 14,476 rpm, `MAX_RPM` = 21,714 rpm) and
    the default `authority = 0.2` spans +-20 % of the hover rpm. With
    `authority = 1.0` the command `-1` stops a motor (0 rpm); above
    `a_i = 0.5 / authority` the command saturates at `MAX_RPM`
    (`info["rpm"]` reports the speeds actually applied).

    | Num | Action                          | Min  | Max |
    |-----|---------------------------------|------|-----|
    | 0   | motor m1 (front right) command  | -1.0 | 1.0 |
    | 1   | motor m2 (rear right) command   | -1.0 | 1.0 |
    | 2   | motor m3 (rear left) command    | -1.0 | 1.0 |
    | 3   | motor m4 (front left) command   | -1.0 | 1.0 |

    Actions outside the box are clipped to it (and `info["action_clipped"]` is
    `True`); a non-finite action or one not of 4 entries raises `ValueError`
    naming `action`.

    ## Motors

    Body frame: x forward, y left, z up, origin at the centre of mass; rotor
    centres at `+-ARM / sqrt(2)` = +-0.02807 m along body x and y. The
    numbering goes clockwise seen from above, starting front right:

    ```
                   +x (front)
                       ^
        m4 (CW)   \    |    /   m1 (CCW)
                   \   |   /
                    \  |  /
    +y (left) <-------- o
                    /     \
                   /       \
        m3 (CCW)  /         \   m2 (CW)
    ```

    | Motor | Position (x, y) in the body frame | Spin (seen from above) | Reaction torque on the body |
    |-------|-----------------------------------|------------------------|-----------------------------|
    | m1    | (+d, -d), front right             | counter-clockwise      | `-KM rpm_1**2` (turns it clockwise) |
    | m2    | (-d, -d), rear right              | clockwise              | `+KM rpm_2**2`              |
    | m3    | (-d, +d), rear left               | counter-clockwise      | `-KM rpm_3**2`              |
    | m4    | (+d, +d), front left              | clockwise              | `+KM rpm_4**2`              |

    Hence, from a level hover (positive angles and rates follow the
    right-hand rule about the axes):

    | Differential command          | Body torque | Response                                 |
    |-------------------------------|-------------|------------------------------------------|
    | left (m3, m4) above right (m1, m2) | `+x`   | roll rate `wx > 0`: right side dips, drifts to `-y` |
    | rear (m2, m3) above front (m1, m4) | `+y`   | pitch rate `wy > 0`: nose dips, drifts to `+x`      |
    | m2, m4 above m1, m3           | `+z`        | yaw rate `wz > 0`: turns counter-clockwise (left)   |

    ## Observation Space

    The observation is the paper's 12-dimensional state, in its order, an
    `ndarray` of shape `(12,)` and dtype `float32`:

    | Num | Observation                                   | Unit  | Min   | Max  |
    |-----|-----------------------------------------------|-------|-------|------|
    | 0   | `x`, position, world frame                    | m     | -Inf  | Inf  |
    | 1   | `y`                                           | m     | -Inf  | Inf  |
    | 2   | `z` (up)                                      | m     | -Inf  | Inf  |
    | 3   | `roll`, Euler angle about the fixed x axis    | rad   | -pi   | pi   |
    | 4   | `pitch`, Euler angle about the fixed y axis   | rad   | -pi   | pi   |
    | 5   | `yaw`, Euler angle about the fixed z axis     | rad   | -pi   | pi   |
    | 6   | `vx`, linear velocity, world frame            | m/s   | -Inf  | Inf  |
    | 7   | `vy`                                          | m/s   | -Inf  | Inf  |
    | 8   | `vz`                                          | m/s   | -Inf  | Inf  |
    | 9   | `wx`, angular velocity, **world frame**       | rad/s | -Inf  | Inf  |
    | 10  | `wy`                                          | rad/s | -Inf  | Inf  |
    | 11  | `wz`                                          | rad/s | -Inf  | Inf  |

    The angles are those of pybullet's `getEulerFromQuaternion`: roll, pitch
    and yaw about the *fixed world* x, y and z axes applied in that order
    (extrinsic x-y-z, the same as intrinsic z-y'-x''), so the body-to-world
    rotation is `R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`; roll and yaw lie in
    `[-pi, pi]`, pitch in `[-pi/2, pi/2]`. The angles wrap at `+-pi` and are
    singular at `pitch = +-pi/2`: within about 4.5 mrad of it pybullet sets
    roll to 0 and puts the whole rotation about z into yaw (which this
    environment then wraps back into `[-pi, pi]`). The angular velocity is
    pybullet's, i.e. in the world frame (as in the paper), *not* the body
    rates; the linear velocity is in the world frame too.

    "Inf" is numerically half the largest float32 (about `1.7e38`), so that
    `check_env` does not warn about infinite bounds. The state constraints
    are not the observation bounds: they are declared in `task`.

    ## Rewards

    Evaluated at the state `x` reached by the step and the applied (clipped)
    action `a`, with `e = x - target` and its angle components wrapped into
    `[-pi, pi)`:

    *r = -(||e<sub>pos</sub>||<sup>2</sup> + 0.1 ||e<sub>angles</sub>||<sup>2</sup>
    + 0.1 ||e<sub>vel</sub>||<sup>2</sup> + 0.01 ||e<sub>rates</sub>||<sup>2</sup>
    + 0.01 ||a||<sup>2</sup>)*

    in SI units (m, rad, m/s, rad/s). The maximum reward is zero, at the
    target with the hover command. Constraint violation is not part of the
    reward; it is reported as a separate cost signal in `info["cost"]`.

    ## Starting State

    Hover (zero angles and velocities) at the constructor's
    `initial_position`, `(0, 0, 60)` by default, unless `reset(options=...)`
    says otherwise:

    | Option               | Value                                                        |
    |----------------------|--------------------------------------------------------------|
    | `"initial_state"`    | a 12-vector (the observation layout), or `"random"`          |
    | `"initial_position"` | a 3-vector (hover there), or `"random"`                      |
    | `"target"`           | a finite 12-vector                                           |
    | `"target_position"`  | a finite 3-vector (hover there)                              |

    The position of an initial state must lie inside the region, its roll and
    yaw in `[-pi, pi]` and its pitch in `(-pi/2, pi/2)` (so the first
    observation reproduces it). `"random"` is hover at a position drawn
    uniformly from the region with `np_random` (seeded by `reset(seed=...)`;
    it needs a bounded region). At most one of `initial_state` and
    `initial_position`, and of `target` and `target_position`, may be given;
    an option applies to that episode only. Unknown keys, malformed values and
    initial positions outside the region raise `ValueError` naming the field.

    ## Episode End

    | Condition                                          | Result                                          |
    |----------------------------------------------------|-------------------------------------------------|
    | `z < 0` (below the ground)                         | `terminated=True`, `info["termination_reason"]` |
    | state non-finite, or any `abs(position_i) > 1e4` m | `terminated=True`, `info["termination_reason"]` |
    | state constraint violated, any tilt, tumbling      | nothing: only `info["cost"] = 1.0` when outside the region or above the speed limit |
    | 400 steps, 20 s (registered `rkmpc_bench/Quadrotor-v0`) | `truncated=True` by `TimeLimit`            |

    The ground is only a termination condition (nothing collides with it).

    ## Arguments

    | Argument           | Default                 | Meaning                                                  |
    |--------------------|-------------------------|----------------------------------------------------------|
    | `physics_hz`       | `240`                   | pybullet steps per second (an integer)                   |
    | `control_hz`       | `20`                    | control steps per second; `physics_hz` must be a whole multiple |
    | `authority`        | `0.2`                   | rpm span of a unit command, as a fraction of `HOVER_RPM`, in `(0, 1]` |
    | `region_lower`     | `(-10.0, -10.0, 10.0)`  | lower corner of the position region in m (`-inf` allowed) |
    | `region_upper`     | `(10.0, 10.0, 200.0)`   | upper corner of the position region in m (`inf` allowed) |
    | `speed_limit`      | `None`                  | bound on `abs(vx)`, `abs(vy)`, `abs(vz)` in m/s (world frame): a positive number, a 3-vector (`inf` allowed) or `None` (no bound); a state constraint like the region |
    | `initial_position` | `(0.0, 0.0, 60.0)`      | default hover start in m, or `"random"`; when not given, checked against the region only when an episode starts from it |
    | `target_position`  | `(5.0, 5.0, 70.0)`      | default hover target in m                                |
    | `render_mode`      | `None`                  | `None` or `"rgb_array"`                                  |

    ```python
    import gymnasium as gym
    import rkmpc_bench.envs

    rkmpc_bench.envs.register_envs()
    env = gym.make("rkmpc_bench/Quadrotor-v0", authority=0.05)
    ```

    ## Task and info

    `env.unwrapped.task` is a :class:`rkmpc_bench.task.Task`: the region as
    `P x <= q` over the 12 states (rows from `box_polytope` with only the
    position bounded, and the velocity where `speed_limit` is given; in
    `box_polytope`'s order, every upper bound, then every lower bound), the
    action box as `H u <= g`, the current episode's
    `target` (12 states), `dt = 1 / control_hz`,
    `state_names=("x", "y", "z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz")`
    and `input_names=("m1", "m2", "m3", "m4")`.

    | `info` key             | Type                | On          | Meaning                                          |
    |------------------------|---------------------|-------------|--------------------------------------------------|
    | `constraint_values`    | `ndarray` (float64) | reset, step | `P x - q`; entries `> 0` are violated            |
    | `constraint_violation` | `float`             | reset, step | `max(P x - q)` in each row's unit (m, or m/s on a speed limit's rows); positive means violated |
    | `cost`                 | `float`             | reset, step | `1.0` if violated, else `0.0`                    |
    | `tracking_error`       | `float`             | reset, step | position error `||(x, y, z) - target[:3]||` in m |
    | `action_clipped`       | `bool`              | step        | whether the action was clipped to the box        |
    | `applied_action`       | `ndarray` (float64) | step        | the (clipped) action actually applied            |
    | `rpm`                  | `ndarray` (float64) | step        | the four rotor speeds applied, in rpm            |
    | `termination_reason`   | `str`               | step        | only when `terminated` is `True`                 |
    | `state`                | `ndarray` (float64) | reset, step | the simulator's state (the observation is its float32 rounding) |

    These are computed from the simulator's float64 state (the observation is
    its float32 rounding). For a non-finite state `constraint_violation` and
    `tracking_error` are `inf`.

    ## Rendering

    `"rgb_array"` returns a 240 x 320 RGB `uint8` image from pybullet's
    software renderer (`ER_TINY_RENDERER`, no display needed): a camera 0.35 m
    from the drone, looking at it from behind-left and above along a fixed
    world direction, so tilt and heading are visible (front rotors red). The
    ground (at z = 0) and a green target marker are drawn as visual-only
    bodies, created only in this render mode; they do not take part in the
    dynamics.

    ## True model

    `true_model()` hands out the privileged rigid-body model of this env
    (:class:`rkmpc_bench.true_model.TrueModel`, for the oracle, the scenario
    certificates and the runner's tube check; no data-driven controller sees
    it): Newton-Euler with this module's constants, one substep per pybullet
    step, integrated with Bullet's own semi-implicit Euler step, in the
    observation's coordinates (numpy and CasADi). It reproduces pybullet to
    round-off (about 1e-13 over 15 control steps, tumbling included; see
    `benchmarks/bench_quadrotor_model.py`) except where its `unmodelled`
    says: at gimbal lock and above Bullet's per-step rotation cap (188 rad/s
    at 240 Hz).

    ## Version History

    * v0: Initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    #: Rendered frame size (height, width) in pixels.
    FRAME_SHAPE = (240, 320)

    def __init__(
        self,
        physics_hz: int = 240,
        control_hz: int = 20,
        authority: float = 0.2,
        region_lower: Sequence[float] = (-10.0, -10.0, 10.0),
        region_upper: Sequence[float] = (10.0, 10.0, 200.0),
        speed_limit: float | Sequence[float] | None = None,
        initial_position: Sequence[float] | str | None = None,
        target_position: Sequence[float] = (5.0, 5.0, 70.0),
        render_mode: str | None = None,
    ):
        super().__init__()
        self._client: int | None = None  # set first: close() and __del__ rely on it

        self.physics_hz = _positive_int(physics_hz, "physics_hz")
        self.control_hz = _positive_int(control_hz, "control_hz")
        if self.physics_hz % self.control_hz != 0:
            raise ValueError(
                f"physics_hz ({physics_hz!r}) must be a whole multiple of control_hz ({control_hz!r})"
            )
        self.substeps = self.physics_hz // self.control_hz
        self.dt = 1.0 / self.control_hz

        self.authority = finite_scalar(authority, "authority")
        if not (0.0 < self.authority <= 1.0):
            raise ValueError(f"authority: expected a number in (0, 1], got {authority!r}")

        lower, upper = box_bounds(region_lower, region_upper, 3, "region_lower", "region_upper")
        self.region_lower = lower
        self.region_upper = upper
        self.speed_limit = _speed_limit(speed_limit)

        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode

        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(4,), dtype=np.float64)
        big = _OBS_BOUND
        obs_high = np.array(
            [big, big, big, _PI32, _PI32, _PI32, big, big, big, big, big, big], dtype=np.float32
        )
        self.observation_space = spaces.Box(low=-obs_high, high=obs_high, dtype=np.float32)

        inf = np.inf
        vmax = self.speed_limit
        P, q = box_polytope(
            np.concatenate([lower, np.full(3, -inf), -vmax, np.full(3, -inf)]),
            np.concatenate([upper, np.full(3, inf), vmax, np.full(3, inf)]),
        )
        H, g = box_polytope(-np.ones(4), np.ones(4))
        self.default_target = _hover_state(as_finite_vector(target_position, 3, "target_position"))
        self._task = Task(
            P=P,
            q=q,
            H=H,
            g=g,
            target=self.default_target,
            dt=self.dt,
            state_names=STATE_NAMES,
            input_names=_INPUT_NAMES,
            state_units=_STATE_UNITS,
            input_units=_INPUT_UNITS,
        )
        self._check_default_at_reset = initial_position is None
        if initial_position is None:
            # (0, 0, 60), checked against the region when an episode starts from it: a tightened region is
            # accepted when every reset gives its own initial state
            self.default_initial_state: np.ndarray | str = _hover_state(
                as_finite_vector((0.0, 0.0, 60.0), 3, "initial_position"))
        elif isinstance(initial_position, str):
            if initial_position != "random":
                raise ValueError(
                    f"initial_position: expected a 3-vector or 'random', got {initial_position!r}"
                )
            self._check_samplable("initial_position")
            self.default_initial_state = "random"
        else:
            pos = as_finite_vector(initial_position, 3, "initial_position")
            self.default_initial_state = self._validated_initial_state(_hover_state(pos), "initial_position")

        # Constants of the step, precomputed once.
        self._hover_rpm = HOVER_RPM
        self._rpm_gain = HOVER_RPM * self.authority
        self._rotor_positions = ROTOR_POSITIONS
        self._yaw_signs = np.array(YAW_SIGNS)
        self._reward_weights = np.array(
            [POSITION_WEIGHT] * 3 + [ANGLE_WEIGHT] * 3 + [VELOCITY_WEIGHT] * 3 + [RATE_WEIGHT] * 3
        )

        self._state: np.ndarray | None = None
        self._markers: tuple[int, int] | None = None
        self._connect()

    # ------------------------------------------------------------------ API

    @property
    def task(self) -> Task:
        """The control problem declared to controllers, with the current episode's target."""
        return self._task

    def true_model(self) -> TrueModel:
        """The rigid-body model of this env, for privileged use (oracle, certificates, tube checks).

        A snapshot of the env's constants and constructor arguments
        (``physics_hz``, ``control_hz``, ``authority``). It models what
        :meth:`step` asks pybullet to do, in the observation's coordinates:

        * **State** ``x = (x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz)``
          (m, rad, m/s, rad/s): world-frame position, pybullet's Euler angles
          (body-to-world rotation ``R = Rz(yaw) Ry(pitch) Rx(roll)``),
          world-frame linear velocity and **world-frame** angular velocity,
          i.e. the float64 state whose float32 rounding is the observation.
        * **Action to forces** (as :meth:`step`): ``rpm_i = clip(HOVER_RPM *
          (1 + authority * u_i), 0, MAX_RPM)`` for the clipped action ``u``;
          thrust ``kf rpm_i**2`` along body z at the rotor centre ``arm *
          ROTOR_POSITIONS_i / ARM``; reaction torque ``km sum_i s_i rpm_i**2``
          about body z (``YAW_SIGNS``); gravity ``-g`` along world z. No drag,
          no damping (the env switches pybullet's off).
        * **Newton-Euler**: ``m dv/dt = R (0, 0, T) - m g e_z``;
          ``I dw_b/dt = tau_b - w_b x I w_b`` with the body rates ``w_b = R^T
          w`` and the gyroscopic term, and ``dw/dt = R dw_b/dt`` (world frame).
        * **Integrator**: one :attr:`TrueModel.substep` is one pybullet step of
          ``h = 1 / physics_hz`` s, the semi-implicit (symplectic) Euler step
          of Bullet's ``btMultiBody`` (the accelerations at the start of the
          step, velocities first, then the pose with the *new* velocities):
          ``v+ = v + h a``, ``w+ = w + h dw/dt``, ``p+ = p + h v+`` and
          ``R+ = exp(h [w+]_x) R`` (exact exponential map, Rodrigues'
          formula), read back into Euler angles as pybullet's
          ``getEulerFromQuaternion`` does away from gimbal lock (``roll =
          atan2(R32, R33)``, ``pitch = asin(-R31)``, ``yaw = atan2(R21,
          R11)``). ``substeps = physics_hz / control_hz`` substeps make a
          control step.

        Measured (``benchmarks/bench_quadrotor_model.py``) it reproduces
        pybullet to floating-point round-off, tumbling included, but it is
        not exact: :attr:`TrueModel.unmodelled` names where it departs. The
        angles wrap at ``+-pi`` (``atan2``), as the observation's do.

        Stage parameters ``p_k`` (constant: the env has no drift and no
        disturbance): ``(mass, gravity, ixx, iyy, izz, arm, kf, km)`` in kg,
        m/s^2, kg m^2 (three), m, N/rpm^2 and N m/rpm^2, the module constants
        ``MASS``, ``GRAVITY``, ``INERTIA``, ``ARM``, ``KF``, ``KM``. The
        action-to-rpm map (``HOVER_RPM``, ``authority``, ``MAX_RPM``) is
        fixed, as in the env, so a changed mass or ``kf`` in ``p`` moves the
        hover command away from 0 (a model mismatch, as on a real vehicle).

        Returns
        -------
        TrueModel
            ``n = 12``, ``m = 4``, ``exact = False``; ``info`` holds the
            parameters by name, ``authority``, ``hover_rpm``, ``max_rpm``,
            ``physics_hz`` and ``integrator``.
        """
        h = 1.0 / self.physics_hz
        maps = (self._hover_rpm, self._rpm_gain, MAX_RPM)
        params = np.array(_MODEL_PARAMETERS, dtype=np.float64)
        nan_state = np.full(12, np.nan)

        def stage_parameters(k: int) -> np.ndarray:
            return params.copy()

        def substep(x, u, p):
            xs = np.asarray(x, dtype=np.float64).tolist()
            if not all(map(math.isfinite, xs)):  # math's trigonometry raises on inf; give NaN instead
                return nan_state.copy()
            out = _rigid_body_substep(
                xs, np.asarray(u, dtype=np.float64).tolist(), np.asarray(p, dtype=np.float64).tolist(),
                h, maps, _SCALAR_OPS,
            )
            return np.array(out, dtype=np.float64)

        def substep_casadi(x, u, p):
            import casadi as ca

            ops = _casadi_ops()
            out = _rigid_body_substep(
                [x[i] for i in range(12)], [u[i] for i in range(4)], [p[i] for i in range(8)], h, maps, ops
            )
            return ca.vertcat(*out)

        max_rate = _BULLET_MAX_STEP_ROTATION * self.physics_hz
        unmodelled = (
            "pybullet contact/solver details (none arise here: nothing in the world collides with the drone)",
            "pybullet's Euler read-out at gimbal lock: within 4.5 mrad of pitch = +-pi/2 it sets roll to 0 and "
            "pitch to +-pi/2 while its own quaternion keeps the exact attitude",
            f"Bullet's cap of one step's rotation at pi/4 rad (|w| > {max_rate:.0f} rad/s at {self.physics_hz} Hz)",
            f"the base velocity clamp at {_MAX_BASE_VELOCITY:g} m/s and rad/s",
            "floating-point round-off (Bullet integrates a quaternion in its own operation order)",
        )
        info = {
            "parameters": dict(zip(_MODEL_PARAMETER_NAMES, _MODEL_PARAMETERS)),
            "parameter_names": _MODEL_PARAMETER_NAMES,
            "authority": self.authority,
            "hover_rpm": self._hover_rpm,
            "max_rpm": MAX_RPM,
            "physics_hz": self.physics_hz,
            "integrator": "semi-implicit Euler (Bullet btMultiBody), exponential map for the attitude",
        }
        return TrueModel(
            n=12, m=4, dt=self.dt, substeps=self.substeps, substep=substep, substep_casadi=substep_casadi,
            stage_parameters=stage_parameters, action_low=self.action_space.low.astype(np.float64),
            action_high=self.action_space.high.astype(np.float64), unmodelled=unmodelled, exact=False,
            name=f"{type(self).__name__}: rigid body, semi-implicit Euler, {self.substeps} substeps of {h:.6g} s",
            info=info,
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode.

        Parameters
        ----------
        seed : int, optional
            Seed of ``self.np_random`` (used by the ``"random"`` initial state).
        options : dict, optional
            At most one of ``"initial_state"`` (12-vector or ``"random"``) and
            ``"initial_position"`` (3-vector or ``"random"``), and at most one
            of ``"target"`` (12-vector) and ``"target_position"`` (3-vector).
            Missing keys take the constructor's defaults.

        Returns
        -------
        observation : ndarray, shape (12,), float32
        info : dict
            ``constraint_values``, ``constraint_violation``, ``cost``, ``tracking_error``.

        Raises
        ------
        ValueError
            On an unknown or conflicting option key, a malformed value or an
            initial state outside the region.
        RuntimeError
            After :meth:`close`.
        """
        super().reset(seed=seed)
        self._require_open("reset")
        options = reset_options(options, _OPTION_KEYS)
        for a, b in (("initial_state", "initial_position"), ("target", "target_position")):
            if a in options and b in options:
                raise ValueError(f"options: give either {a!r} or {b!r}, not both")

        if "target" in options:
            target = as_finite_vector(options["target"], 12, "target").copy()
        elif "target_position" in options:
            target = _hover_state(as_finite_vector(options["target_position"], 3, "target_position"))
        else:
            target = self.default_target

        if "initial_state" in options:
            state = self._initial_state_option(options["initial_state"], "initial_state", 12)
        elif "initial_position" in options:
            state = self._initial_state_option(options["initial_position"], "initial_position", 3)
        elif isinstance(self.default_initial_state, str):
            state = self._random_hover_state()
        elif self._check_default_at_reset:
            state = self._validated_initial_state(self.default_initial_state, "initial_position")
        else:
            state = self.default_initial_state

        self._task = self._task.with_target(target)
        self._set_simulator_state(state)
        self._state = self._read_state()
        if self._markers is not None:
            _pb.resetBasePositionAndOrientation(
                self._markers[1], target[:3].tolist(), (0.0, 0.0, 0.0, 1.0), physicsClientId=self._client
            )
        return self._observation(), self._state_info(self._state)

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Hold the motor command ``action`` for one control period ``dt``.

        Parameters
        ----------
        action : array_like, shape (4,)
            Normalised motor commands; clipped to ``[-1, 1]``.

        Returns
        -------
        observation : ndarray, shape (12,), float32
        reward : float
            Negative quadratic tracking cost (see the class docstring).
        terminated : bool
            ``True`` if the drone fell below ``z = 0``, left ``|p_i| <= 1e4`` m
            or its state became non-finite.
        truncated : bool
            Always ``False`` (time limits belong to ``TimeLimit``).
        info : dict
            See the class docstring.

        Raises
        ------
        ValueError
            If the action is non-finite or not of 4 entries.
        RuntimeError
            If called before :meth:`reset` or after :meth:`close`.
        """
        self._require_open("step")
        if self._state is None:
            raise RuntimeError("QuadrotorEnv.step called before reset()")
        raw = as_finite_vector(action, 4, "action")
        applied = np.clip(raw, -1.0, 1.0)
        clipped = bool(np.any(applied != raw))

        rpm = self._hover_rpm + self._rpm_gain * applied
        np.clip(rpm, 0.0, MAX_RPM, out=rpm)
        w2 = rpm * rpm
        t1, t2, t3, t4 = (KF * w2).tolist()
        torque = (0.0, 0.0, float(KM * (self._yaw_signs @ w2)))
        f1, f2, f3, f4 = (0.0, 0.0, t1), (0.0, 0.0, t2), (0.0, 0.0, t3), (0.0, 0.0, t4)
        r1, r2, r3, r4 = self._rotor_positions

        force, apply_torque, sim_step = _pb.applyExternalForce, _pb.applyExternalTorque, _pb.stepSimulation
        body, cid, frame = self._body, self._client, _pb.LINK_FRAME
        for _ in range(self.substeps):
            # pybullet clears external forces after every stepSimulation: apply them each substep.
            # A LINK_FRAME torque on the base is a body-frame torque in pybullet 3.2.7 (some
            # older releases swapped the frames, bullet3 issue #1949); a test pins this.
            force(body, -1, f1, r1, frame, physicsClientId=cid)
            force(body, -1, f2, r2, frame, physicsClientId=cid)
            force(body, -1, f3, r3, frame, physicsClientId=cid)
            force(body, -1, f4, r4, frame, physicsClientId=cid)
            apply_torque(body, -1, torque, frame, physicsClientId=cid)
            sim_step(physicsClientId=cid)
        self._state = x = self._read_state()

        info = self._state_info(x)
        info["action_clipped"] = clipped
        info["applied_action"] = applied
        info["rpm"] = rpm

        terminated = False
        finite = bool(np.isfinite(x).all())
        if not finite:
            terminated = True
            info["termination_reason"] = "state became non-finite"
        elif x[2] < 0.0:
            terminated = True
            info["termination_reason"] = f"below the ground: z = {x[2]:.4g} m < 0"
        elif max(abs(x[0]), abs(x[1]), abs(x[2])) > POSITION_LIMIT:
            terminated = True
            info["termination_reason"] = f"position diverged: |p_i| > {POSITION_LIMIT:g} m"

        if finite:
            err = x - self._task.target
            err[3:6] = (err[3:6] + math.pi) % _TWO_PI - math.pi
            reward = -(float(self._reward_weights @ (err * err)) + ACTION_WEIGHT * float(applied @ applied))
        else:
            reward = -np.inf
        return self._observation(), reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        """Draw the drone with pybullet's software renderer (``render_mode="rgb_array"``).

        Returns
        -------
        ndarray or None
            A ``(240, 320, 3)`` ``uint8`` image, or ``None`` without a render mode.
        """
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Pass render_mode="rgb_array" to the constructor (or gym.make).'
            )
            return None
        self._require_open("render")
        cid = self._client
        height, width = self.FRAME_SHAPE
        if self._state is not None and np.isfinite(self._state[:3]).all():
            focus = self._state[:3].tolist()
        else:
            focus = self.default_target[:3].tolist()
        view = _pb.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=focus, distance=0.35, yaw=-60.0, pitch=-25.0, roll=0.0,
            upAxisIndex=2, physicsClientId=cid,
        )
        proj = _pb.computeProjectionMatrixFOV(
            fov=60.0, aspect=width / height, nearVal=0.02, farVal=10000.0, physicsClientId=cid
        )
        _, _, rgba, _, _ = _pb.getCameraImage(
            width, height, viewMatrix=view, projectionMatrix=proj,
            renderer=_pb.ER_TINY_RENDERER, physicsClientId=cid,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect this environment's physics server; safe to call repeatedly."""
        client, self._client = self._client, None
        if client is not None:
            try:
                _pb.disconnect(physicsClientId=client)
            except Exception:  # already gone (e.g. at interpreter shutdown)
                pass
        super().close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------ internals

    def _connect(self) -> None:
        cid = _pb.connect(_pb.DIRECT)
        if cid < 0:
            raise RuntimeError("pybullet: could not start a DIRECT physics server")
        self._client = cid
        _pb.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=cid)
        _pb.setTimeStep(1.0 / self.physics_hz, physicsClientId=cid)
        self._body = _pb.loadURDF(
            str(URDF_PATH),
            basePosition=self.default_target[:3].tolist(),
            flags=_pb.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=cid,
        )
        # The module constants are the source of truth for mass and inertia.
        _pb.changeDynamics(
            self._body,
            -1,
            mass=MASS,
            localInertiaDiagonal=list(INERTIA),
            linearDamping=0.0,
            angularDamping=0.0,
            maxJointVelocity=_MAX_BASE_VELOCITY,
            activationState=_pb.ACTIVATION_STATE_DISABLE_SLEEPING,
            physicsClientId=cid,
        )
        if self.render_mode == "rgb_array":
            self._markers = self._add_markers()

    def _add_markers(self) -> tuple[int, int]:
        """Visual-only ground and target marker (no collision shape, no mass)."""
        cid = self._client
        ground_shape = _pb.createVisualShape(
            _pb.GEOM_BOX, halfExtents=[5000.0, 5000.0, 0.01], rgbaColor=[0.55, 0.7, 0.5, 1.0],
            physicsClientId=cid,
        )
        ground = _pb.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=ground_shape,
            basePosition=[0.0, 0.0, -0.01], physicsClientId=cid,
        )
        target_shape = _pb.createVisualShape(
            _pb.GEOM_SPHERE, radius=0.03, rgbaColor=[0.1, 0.8, 0.1, 1.0], physicsClientId=cid
        )
        target = _pb.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=target_shape,
            basePosition=self.default_target[:3].tolist(), physicsClientId=cid,
        )
        return ground, target

    def _require_open(self, what: str) -> None:
        if self._client is None:
            raise RuntimeError(f"QuadrotorEnv.{what} called after close()")

    def _set_simulator_state(self, x: np.ndarray) -> None:
        cid = self._client
        quat = _pb.getQuaternionFromEuler(x[3:6].tolist(), physicsClientId=cid)
        _pb.resetBasePositionAndOrientation(self._body, x[0:3].tolist(), quat, physicsClientId=cid)
        _pb.resetBaseVelocity(self._body, x[6:9].tolist(), x[9:12].tolist(), physicsClientId=cid)

    def _read_state(self) -> np.ndarray:
        cid = self._client
        pos, quat = _pb.getBasePositionAndOrientation(self._body, physicsClientId=cid)
        lin, ang = _pb.getBaseVelocity(self._body, physicsClientId=cid)
        roll, pitch, yaw = _pb.getEulerFromQuaternion(quat, physicsClientId=cid)
        if not -math.pi <= yaw <= math.pi:
            # pybullet's gimbal-lock branch can return yaw outside [-pi, pi].
            yaw = (yaw + math.pi) % _TWO_PI - math.pi
        return np.array((*pos, roll, pitch, yaw, *lin, *ang), dtype=np.float64)

    def _observation(self) -> np.ndarray:
        return self._state.astype(np.float32)

    def _state_info(self, x: np.ndarray) -> dict[str, Any]:
        finite = bool(np.isfinite(x).all())
        if finite:
            values = self._task.P @ x - self._task.q
            violation = float(values.max())
            d = x[:3] - self._task.target[:3]
            tracking = math.sqrt(float(d @ d))
        else:
            with np.errstate(invalid="ignore", over="ignore"):
                values = self._task.P @ x - self._task.q
            violation = math.inf
            tracking = math.inf
        return {
            "constraint_values": values,
            "constraint_violation": violation,
            "cost": 1.0 if violation > 0 else 0.0,
            "tracking_error": tracking,
            "state": np.array(x, dtype=np.float64, copy=True),
        }

    def _initial_state_option(self, value, field: str, size: int) -> np.ndarray:
        if isinstance(value, str):
            if value != "random":
                raise ValueError(f"{field}: expected a {size}-vector or 'random', got {value!r}")
            self._check_samplable(field)
            return self._random_hover_state()
        vec = as_finite_vector(value, size, field)
        state = _hover_state(vec) if size == 3 else vec.copy()
        return self._validated_initial_state(state, field)

    def _random_hover_state(self) -> np.ndarray:
        return _hover_state(self.np_random.uniform(self.region_lower, self.region_upper))

    def _validated_initial_state(self, x: np.ndarray, field: str) -> np.ndarray:
        problems = []
        for i, name in enumerate(STATE_NAMES[:3]):
            if x[i] < self.region_lower[i]:
                problems.append(f"{name} = {x[i]:g} < lower bound {self.region_lower[i]:g}")
            if x[i] > self.region_upper[i]:
                problems.append(f"{name} = {x[i]:g} > upper bound {self.region_upper[i]:g}")
        if problems:
            raise ValueError(f"{field} {x[:3].tolist()} is outside the region: " + "; ".join(problems))
        for i in (3, 5):
            if not -math.pi <= x[i] <= math.pi:
                raise ValueError(f"{field}: {STATE_NAMES[i]} = {x[i]:g} rad must lie in [-pi, pi]")
        if not abs(x[4]) < math.pi / 2:
            raise ValueError(f"{field}: pitch = {x[4]:g} rad must lie in (-pi/2, pi/2)")
        return x

    def _check_samplable(self, field: str) -> None:
        if not (np.isfinite(self.region_lower).all() and np.isfinite(self.region_upper).all()):
            raise ValueError(
                f"{field}: 'random' samples the region uniformly and needs finite bounds, got "
                f"region_lower={self.region_lower.tolist()}, region_upper={self.region_upper.tolist()}"
            )


def _speed_limit(value) -> np.ndarray:
    """``speed_limit`` as the bound on ``(|vx|, |vy|, |vz|)`` in m/s: ``inf`` each for ``None``."""
    if value is None:
        return np.full(3, np.inf)
    try:
        v = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    except (TypeError, ValueError):
        raise ValueError(f"speed_limit: expected None, a positive number or a 3-vector of them (m/s), "
                         f"got {value!r}") from None
    if isinstance(value, bool) or np.any(np.isnan(v)) or np.any(v <= 0):
        raise ValueError(f"speed_limit: expected None, a positive number or a 3-vector of them (m/s, inf allowed), "
                         f"got {value!r}")
    return v


def _hover_state(position: np.ndarray) -> np.ndarray:
    """The 12-state of hover (level, at rest) at ``position``."""
    x = np.zeros(12)
    x[:3] = position
    return x


def _positive_int(value, name: str) -> int:
    """``value`` as a positive int (integral floats accepted), or a ``ValueError`` naming ``name``."""
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    if isinstance(value, (int, np.integer)):
        out = int(value)
    elif isinstance(value, (float, np.floating)) and float(value).is_integer():
        out = int(value)
    else:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    if out < 1:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return out


# ------------------------------------------------- true model (privileged)


class _Ops:
    """The elementary functions :func:`_rigid_body_substep` uses, for one number type."""

    __slots__ = ("sin", "cos", "atan2", "asin", "fmin", "fmax")

    def __init__(self, sin, cos, atan2, asin, fmin, fmax):
        self.sin, self.cos, self.atan2, self.asin, self.fmin, self.fmax = sin, cos, atan2, asin, fmin, fmax


_SCALAR_OPS = _Ops(math.sin, math.cos, math.atan2, math.asin, min, max)


def _casadi_ops() -> _Ops:
    import casadi as ca

    return _Ops(ca.sin, ca.cos, ca.atan2, ca.asin, ca.fmin, ca.fmax)


def _horner(coeffs: tuple[float, ...], s):
    """``sum_n coeffs[n] s**n`` by Horner's rule."""
    acc = coeffs[-1]
    for c in coeffs[-2::-1]:
        acc = acc * s + c
    return acc


def _rigid_body_substep(x, u, p, h: float, maps: tuple[float, float, float], ops: _Ops) -> list:
    """One semi-implicit Euler step of the quadrotor's rigid-body dynamics (see ``QuadrotorEnv.true_model``).

    The same operations serve floats (``ops = _SCALAR_OPS``) and CasADi
    scalars (``_casadi_ops()``), so the numpy and CasADi substeps agree to
    round-off by construction.

    Parameters
    ----------
    x : sequence of 12 scalars
        State (m, rad, m/s, rad/s; world-frame velocities and angular velocity).
    u : sequence of 4 scalars
        Clipped normalised motor commands.
    p : sequence of 8 scalars
        ``(mass, gravity, ixx, iyy, izz, arm, kf, km)`` in kg, m/s^2, kg m^2, m, N/rpm^2, N m/rpm^2.
    h : float
        Step length in s.
    maps : (float, float, float)
        ``(hover_rpm, rpm_gain, max_rpm)``: ``rpm_i = clip(hover_rpm + rpm_gain u_i, 0, max_rpm)``.
    ops : _Ops
        The elementary functions for the number type of ``x``, ``u`` and ``p``.

    Returns
    -------
    list of 12 scalars
        The state after ``h`` seconds.
    """
    mass, gravity, ixx, iyy, izz, arm, kf, km = p
    hover_rpm, rpm_gain, max_rpm = maps

    # Rotor speeds (the env's map and clip), thrusts and body torques.
    thrust = tau_x = tau_y = tau_z = 0.0
    for i in range(4):
        rpm = ops.fmin(ops.fmax(hover_rpm + rpm_gain * u[i], 0.0), max_rpm)
        w2 = rpm * rpm
        f = kf * w2
        dx, dy = _ROTOR_DIRECTIONS[i]
        thrust = thrust + f
        tau_x = tau_x + (arm * dy) * f  # (r x f e_z)_x = r_y f
        tau_y = tau_y - (arm * dx) * f  # (r x f e_z)_y = -r_x f
        tau_z = tau_z + (YAW_SIGNS[i] * km) * w2

    # Body-to-world rotation R = Rz(yaw) Ry(pitch) Rx(roll).
    cr, sr = ops.cos(x[3]), ops.sin(x[3])
    cp, sp = ops.cos(x[4]), ops.sin(x[4])
    cy, sy = ops.cos(x[5]), ops.sin(x[5])
    r00, r01, r02 = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    r10, r11, r12 = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    r20, r21, r22 = -sp, cp * sr, cp * cr

    # Newton: world-frame acceleration.
    t_m = thrust / mass
    ax, ay, az = r02 * t_m, r12 * t_m, r22 * t_m - gravity

    # Euler, in the body frame, with the gyroscopic term; back to the world frame.
    wx, wy, wz = x[9], x[10], x[11]
    bx = r00 * wx + r10 * wy + r20 * wz
    by = r01 * wx + r11 * wy + r21 * wz
    bz = r02 * wx + r12 * wy + r22 * wz
    dbx = (tau_x - (izz - iyy) * by * bz) / ixx
    dby = (tau_y - (ixx - izz) * bz * bx) / iyy
    dbz = (tau_z - (iyy - ixx) * bx * by) / izz

    # Semi-implicit Euler: velocities first ...
    vx, vy, vz = x[6] + h * ax, x[7] + h * ay, x[8] + h * az
    wx = wx + h * (r00 * dbx + r01 * dby + r02 * dbz)
    wy = wy + h * (r10 * dbx + r11 * dby + r12 * dbz)
    wz = wz + h * (r20 * dbx + r21 * dby + r22 * dbz)

    # ... then the pose with the new velocities: R+ = exp(h [w+]_x) R (Rodrigues' formula,
    # E = (1 - b s) I + a [phi]_x + b phi phi^T with a = sin(t)/t, b = (1 - cos(t))/t^2, s = t^2).
    px, py, pz = h * wx, h * wy, h * wz
    s = px * px + py * py + pz * pz
    a = _horner(_SINC_COEFFS, s)
    b = _horner(_COSC_COEFFS, s)
    c = 1.0 - b * s
    e00, e01, e02 = c + b * px * px, b * px * py - a * pz, b * px * pz + a * py
    e10, e11, e12 = b * py * px + a * pz, c + b * py * py, b * py * pz - a * px
    e20, e21, e22 = b * pz * px - a * py, b * pz * py + a * px, c + b * pz * pz
    n00 = e00 * r00 + e01 * r10 + e02 * r20
    n10 = e10 * r00 + e11 * r10 + e12 * r20
    n20 = e20 * r00 + e21 * r10 + e22 * r20
    n21 = e20 * r01 + e21 * r11 + e22 * r21
    n22 = e20 * r02 + e21 * r12 + e22 * r22

    return [
        x[0] + h * vx, x[1] + h * vy, x[2] + h * vz,
        ops.atan2(n21, n22), ops.asin(ops.fmin(ops.fmax(-n20, -1.0), 1.0)), ops.atan2(n10, n00),
        vx, vy, vz, wx, wy, wz,
    ]
