"""A classical cascaded PID position controller for the quadrotor.

:class:`PIDHover` is the *classical reference* of the quadrotor benchmark,
not a data-driven controller: it learns nothing from data and instead knows
the nominal vehicle parameters (mass, arm, rotor coefficients, inertia, hover
rpm, motor authority; the Crazyflie 2.x values of
:mod:`rkmpc_bench.envs.crazyflie` by default). Everything about the episode
(target, sampling time) it reads from the env's declared
:class:`~rkmpc_bench.task.Task`, like every controller of the suite.

It also stabilises data collection: with ``data.policy: {controller:
pid-hover, noise: ...}`` the config wraps it in
:class:`rkmpc_bench.data.ControllerExploration`, which adds uniform noise to
the PID action, so that recorded trajectories sample the hover region instead
of a tumbling drone (ERRATA, "The quadrotor experiment, measured").

The parameter defaults come from :mod:`rkmpc_bench.envs.crazyflie`, the
module the env takes them from too; it needs no pybullet, so neither does
importing the controller.
"""
from __future__ import annotations

import math

import numpy as np

from rkmpc_bench.envs.crazyflie import ARM, GRAVITY, INERTIA, KF, KM, MASS, STATE_NAMES, THRUST_TO_WEIGHT
from rkmpc_bench.validation import nonnegative_scalar, positive_scalar

from .base import Controller, StepStats

__all__ = ["PIDHover"]

_N_STATES = len(STATE_NAMES)
_N_MOTORS = 4
_TWO_PI = 2.0 * math.pi


class PIDHover(Controller):
    r"""Cascaded PD/PID position controller with an X-configuration mixer.

    The classical reference controller of the quadrotor benchmark: it knows
    the nominal vehicle parameters (constructor arguments, Crazyflie 2.x
    defaults) and is tuned by hand; ``fit`` learns nothing.

    Observation layout (the quadrotor env's): ``[x, y, z, roll, pitch, yaw,
    vx, vy, vz, wx, wy, wz]``, angles as pybullet's Euler angles
    (``R = Rz(yaw) Ry(pitch) Rx(roll)``), velocities and angular velocity in
    the world frame.

    **Outer loop (position).** A position loop commands a velocity, a
    velocity loop an acceleration. With ``e_p`` the position error to the
    task's target and ``v_t`` the target's velocity,

    * ``v_d,xy = kp_xy e_p,xy`` (norm limited to ``max_speed_xy``) and
      ``a_xy = kv_xy (v_t,xy + v_d,xy - v_xy)`` (norm limited to
      ``g tan(max_tilt)``);
    * ``v_d,z = kp_z e_p,z`` (limited to ``+-max_speed_z``) and
      ``a_z = kv_z (v_t,z + v_d,z - v_z) + ki_z \int e_p,z dt`` (limited to
      ``+-max_accel_z``). The integral (anti-windup) only accumulates while
      ``|e_p,z| <= i_band_z`` and is clamped to ``+-i_limit_z`` m s; it
      absorbs a thrust or mass mismatch of up to ``ki_z i_limit_z / g``
      (about 5 % with the defaults).

    Near the target this is a PD law with position gain ``kp kv`` and
    velocity gain ``kv``; far from it the speed limits keep the approach
    slow enough to stop without overshoot.

    The horizontal acceleration is rotated into the yaw-aligned frame and
    turned into the desired tilt (``pitch_d = atan(a_fwd / (g + a_z))``,
    ``roll_d = -atan(a_left / (g + a_z))``, each clipped to ``+-max_tilt``),
    and the collective thrust is ``T = m (g + a_z) / (cos(roll) cos(pitch))``.
    The desired yaw is the target's.

    **Inner loop (attitude).** ``tau = I (kp_att e_angle - kd_att w_body)``
    for roll and pitch and with ``kp_yaw, kd_yaw`` for yaw, where ``w_body =
    R^T w_world`` and the yaw error is wrapped into ``[-pi, pi)``.

    **Mixer.** The thrust and the torques are distributed over the motors by
    inverting the X-configuration map (motors m1..m4 front right, rear right,
    rear left, front left; m1, m3 counter-clockwise)::

        T     = f1 + f2 + f3 + f4
        tau_x = d (-f1 - f2 + f3 + f4)          d = arm / sqrt(2)
        tau_y = d (-f1 + f2 + f3 - f4)
        tau_z = (km / kf) (-f1 + f2 - f3 + f4)

    Attitude has priority: the collective thrust is moved (and, if needed,
    the torques scaled down) so that every rotor thrust stays in the range
    the commands can reach. Each thrust becomes ``rpm_i = sqrt(f_i / kf)`` and
    the command ``a_i = (rpm_i / hover_rpm - 1) / authority``, clipped to
    ``[-1, 1]``.

    Parameters
    ----------
    kp_xy, kv_xy : float
        Horizontal position gain (1/s: m of error -> m/s of desired velocity)
        and velocity gain (1/s: m/s of error -> m/s^2 of acceleration).
    kp_z, kv_z, ki_z : float
        Vertical position (1/s), velocity (1/s) and integral (1/s^3) gains.
    max_speed_xy, max_speed_z : float
        Largest commanded horizontal speed and climb/descent rate, in m/s.
    kp_att, kd_att : float
        Roll/pitch angle (1/s^2) and rate (1/s) gains (angular acceleration per unit error).
    kp_yaw, kd_yaw : float
        Yaw angle and rate gains.
    max_tilt : float
        Largest commanded roll or pitch in rad.
    max_accel_z : float
        Largest commanded vertical acceleration magnitude in m/s^2.
    i_limit_z : float
        Clamp of the altitude error integral, in m s (anti-windup).
    i_band_z : float
        The integral accumulates only while the altitude error is at most this, in m.
    mass, arm, kf, km, inertia, gravity : float
        Nominal vehicle parameters (kg, m, N/rpm^2, N m/rpm^2, kg m^2
        diagonal, m/s^2); Crazyflie 2.x defaults.
    hover_rpm : float, optional
        The env's hover rpm (the rpm of the command 0); default ``sqrt(m g / (4 kf))``.
    max_rpm : float, optional
        Largest rotor speed; default ``sqrt(2.25) * hover_rpm`` (thrust-to-weight 2.25).
    authority : float
        The env's motor authority: a unit command moves the rpm by
        ``authority * hover_rpm``. Must match the env's ``authority``.
    """

    name = "pid-hover"

    def __init__(
        self,
        kp_xy: float = 0.6,
        kv_xy: float = 1.6,
        kp_z: float = 0.8,
        kv_z: float = 2.4,
        ki_z: float = 0.5,
        kp_att: float = 36.0,
        kd_att: float = 9.0,
        kp_yaw: float = 16.0,
        kd_yaw: float = 6.0,
        max_speed_xy: float = 2.0,
        max_speed_z: float = 2.0,
        max_tilt: float = 0.3,
        max_accel_z: float = 3.0,
        i_limit_z: float = 1.0,
        i_band_z: float = 0.5,
        mass: float = MASS,
        arm: float = ARM,
        kf: float = KF,
        km: float = KM,
        inertia=INERTIA,
        gravity: float = GRAVITY,
        hover_rpm: float | None = None,
        max_rpm: float | None = None,
        authority: float = 0.2,
    ):
        super().__init__()
        gains = dict(kp_xy=kp_xy, kv_xy=kv_xy, kp_z=kp_z, kv_z=kv_z, ki_z=ki_z, kp_att=kp_att,
                     kd_att=kd_att, kp_yaw=kp_yaw, kd_yaw=kd_yaw, i_limit_z=i_limit_z, i_band_z=i_band_z)
        for key, value in gains.items():
            setattr(self, key, nonnegative_scalar(value, key))
        positives = dict(max_speed_xy=max_speed_xy, max_speed_z=max_speed_z, max_tilt=max_tilt, max_accel_z=max_accel_z, mass=mass, arm=arm, kf=kf, km=km,
                         gravity=gravity, authority=authority)
        for key, value in positives.items():
            setattr(self, key, positive_scalar(value, key))
        if self.max_tilt >= math.pi / 2:
            raise ValueError(f"max_tilt: must be below pi/2 rad, got {max_tilt!r}")
        if self.authority > 1.0:
            raise ValueError(f"authority: expected a number in (0, 1], got {authority!r}")
        try:
            inertia_arr = np.asarray(inertia, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"inertia: expected 3 numbers, got {inertia!r}") from exc
        if inertia_arr.shape != (3,) or not np.all(np.isfinite(inertia_arr)) or np.any(inertia_arr <= 0):
            raise ValueError(f"inertia: expected 3 positive numbers (kg m^2), got {inertia!r}")
        self.inertia = inertia_arr
        self.hover_rpm = (
            math.sqrt(self.mass * self.gravity / (4.0 * self.kf))
            if hover_rpm is None else positive_scalar(hover_rpm, "hover_rpm")
        )
        self.max_rpm = (
            math.sqrt(THRUST_TO_WEIGHT) * self.hover_rpm if max_rpm is None else positive_scalar(max_rpm, "max_rpm")
        )

        d = self.arm / math.sqrt(2.0)
        c = self.km / self.kf
        mix = np.array([
            [1.0, 1.0, 1.0, 1.0],
            [-d, -d, d, d],
            [-d, d, d, -d],
            [-c, c, -c, c],
        ])
        self._unmix = np.linalg.inv(mix)  # (f1..f4) = unmix @ (T, tau_x, tau_y, tau_z)
        rpm_lo = self.hover_rpm * (1.0 - self.authority)
        rpm_hi = min(self.hover_rpm * (1.0 + self.authority), self.max_rpm)
        self._f_lo = self.kf * rpm_lo**2
        self._f_hi = self.kf * rpm_hi**2
        self._max_accel_xy = self.gravity * math.tan(self.max_tilt)
        self._task = None
        self._integral_z = 0.0

    # ------------------------------------------------------------- interface

    def fit(self, dataset) -> "PIDHover":
        """Learn nothing (a classical controller); return ``self``."""
        return self

    def reset(self, obs, task) -> None:
        """Start an episode: read the target and ``dt`` from ``task``, clear the integrator.

        ``obs`` is only checked (12 finite entries) and may be ``None``.
        """
        self.validate(task)
        if obs is not None:
            obs = np.asarray(obs, dtype=float)
            if obs.shape != (_N_STATES,):
                raise ValueError(f"obs: expected 12 entries, got shape {obs.shape}")
        self._task = task
        self._target = np.asarray(task.target, dtype=float)
        self._dt = float(task.dt)
        self._integral_z = 0.0
        self.last_stats = StepStats()

    def validate(self, task) -> None:
        """Check that ``task`` is the quadrotor's: its 12 named states and 4 motor commands."""
        if task.n != _N_STATES or task.m != _N_MOTORS:
            raise ValueError(
                f"task: PIDHover needs the quadrotor's 12 states and 4 motors, got {task.n} and {task.m}"
            )
        if tuple(task.state_names) != STATE_NAMES:
            raise ValueError(
                f"task.state_names: PIDHover needs the quadrotor's layout {STATE_NAMES}, got {tuple(task.state_names)}"
            )

    def act(self, obs) -> np.ndarray:
        """The motor commands in ``[-1, 1]^4`` for observation ``obs``."""
        if self._task is None:
            raise RuntimeError("PIDHover.act called before reset()")
        x = np.asarray(obs, dtype=float)
        if x.shape != (_N_STATES,):
            raise ValueError(f"obs: expected 12 entries, got shape {x.shape}")
        tgt = self._target
        g = self.gravity
        roll, pitch, yaw = x[3], x[4], x[5]

        # Outer loop: position -> velocity -> acceleration.
        e_p = tgt[0:3] - x[0:3]
        vx = self.kp_xy * e_p[0]
        vy = self.kp_xy * e_p[1]
        speed = math.hypot(vx, vy)
        if speed > self.max_speed_xy:
            vx, vy = vx * self.max_speed_xy / speed, vy * self.max_speed_xy / speed
        ax = self.kv_xy * (tgt[6] + vx - x[6])
        ay = self.kv_xy * (tgt[7] + vy - x[7])
        norm_xy = math.hypot(ax, ay)
        if norm_xy > self._max_accel_xy:
            ax, ay = ax * self._max_accel_xy / norm_xy, ay * self._max_accel_xy / norm_xy
        if abs(e_p[2]) <= self.i_band_z:  # conditional integration: no wind-up during a climb
            self._integral_z = min(max(self._integral_z + e_p[2] * self._dt, -self.i_limit_z), self.i_limit_z)
        vz = _clip(self.kp_z * e_p[2], self.max_speed_z)
        az = self.kv_z * (tgt[8] + vz - x[8]) + self.ki_z * self._integral_z
        az = _clip(az, self.max_accel_z)

        # Acceleration -> desired tilt and collective thrust.
        cy, sy = math.cos(yaw), math.sin(yaw)
        a_fwd = cy * ax + sy * ay
        a_left = -sy * ax + cy * ay
        lift = g + az
        pitch_d = _clip(math.atan2(a_fwd, lift), self.max_tilt)
        roll_d = _clip(-math.atan2(a_left, lift), self.max_tilt)
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        thrust = self.mass * lift / tilt

        # Inner loop: attitude -> body torques.
        w_body = _rotation(roll, pitch, yaw).T @ x[9:12]
        e_yaw = (tgt[5] - yaw + math.pi) % _TWO_PI - math.pi
        alpha = np.array([
            self.kp_att * (roll_d - roll) - self.kd_att * w_body[0],
            self.kp_att * (pitch_d - pitch) - self.kd_att * w_body[1],
            self.kp_yaw * e_yaw - self.kd_yaw * w_body[2],
        ])
        tau = self.inertia * alpha

        action = self._mix(thrust, tau)
        self.last_stats = StepStats(solver_time_s=0.0, status="optimal")
        return action

    # -------------------------------------------------------------- internals

    def _mix(self, thrust: float, tau: np.ndarray) -> np.ndarray:
        """Rotor thrusts for (thrust, tau) with attitude priority, as normalised commands."""
        f_diff = self._unmix[:, 1:] @ tau  # the torque part; the thrust part is T/4 per rotor
        spread = float(f_diff.max() - f_diff.min())
        span = self._f_hi - self._f_lo
        if spread > span:  # torques alone exceed the range: scale them down, centre the thrust
            f_diff *= span / spread
            per_rotor = self._f_lo - float(f_diff.min())
        else:
            lo = self._f_lo - float(f_diff.min())
            hi = self._f_hi - float(f_diff.max())
            per_rotor = min(max(thrust / 4.0, lo), hi)
        f = np.maximum(per_rotor + f_diff, 0.0)
        rpm = np.sqrt(f / self.kf)
        return np.clip((rpm / self.hover_rpm - 1.0) / self.authority, -1.0, 1.0)


def _rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body-to-world rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)
