"""Test helpers: exploration policies built on :class:`~rkmpc_bench.controllers.pid_hover.PIDHover`.

Moved here from ``controllers/pid_hover.py``, where nothing but the tests used
them. The benchmark's own data collection around the PID is
:class:`rkmpc_bench.data.ControllerExploration` (``data.policy: {controller:
pid-hover, noise: ...}``).
"""
from __future__ import annotations

import numpy as np

from rkmpc_bench.controllers.pid_hover import PIDHover
from rkmpc_bench.validation import nonnegative_scalar

__all__ = ["HoverExploration", "perturbed_policy", "make_hover_exploration"]


class HoverExploration:
    """A data-collection policy: the PID action plus i.i.d. uniform noise on each motor.

    Calling it as ``policy(obs, rng)`` (the :data:`rkmpc_bench.data.Policy`
    signature) returns ``clip(pid.act(obs) + rng.uniform(-scale, scale, 4), -1, 1)``.

    ``reset(obs, task)`` resets the wrapped controller (target, ``dt``,
    integrator) and must be called before the first call and whenever the
    task's target changes. :func:`rkmpc_bench.data.collect` calls it at the
    start of every trajectory (it calls ``policy.reset(obs, task)`` on any
    policy that has one), so the integrator of a controller with ``ki_z > 0``
    starts from zero in each trajectory; used outside ``collect``, call it
    yourself.

    Attributes
    ----------
    controller : PIDHover
        The stabilising controller.
    scale : float
        Half-width of the uniform noise, in command units (``0 <= scale <= 2``).
    """

    def __init__(self, controller: PIDHover, scale: float):
        if not isinstance(controller, PIDHover):
            raise ValueError(f"controller: expected a PIDHover, got {type(controller).__name__}")
        scale_f = nonnegative_scalar(scale, "scale")
        if scale_f > 2.0:
            raise ValueError(f"scale: expected a number in [0, 2], got {scale!r}")
        self.controller = controller
        self.scale = scale_f

    def reset(self, obs, task) -> None:
        """Reset the wrapped controller for ``task`` (see the class docstring)."""
        self.controller.reset(obs, task)

    def __call__(self, obs, rng: np.random.Generator) -> np.ndarray:
        action = self.controller.act(obs)
        if self.scale > 0.0:
            action = action + rng.uniform(-self.scale, self.scale, size=action.shape)
        return np.clip(action, -1.0, 1.0)


def perturbed_policy(controller: PIDHover, scale: float) -> HoverExploration:
    """The PID action of ``controller`` plus uniform noise of half-width ``scale`` per motor.

    The caller resets the controller (``controller.reset(obs, task)`` or the
    returned policy's ``reset``) before use; see :class:`HoverExploration`.
    """
    return HoverExploration(controller, scale)


def make_hover_exploration(task, scale: float, **pid_kwargs) -> HoverExploration:
    """A ready-to-use exploration policy: a fresh :class:`PIDHover` reset for ``task``, plus noise.

    Parameters
    ----------
    task : rkmpc_bench.task.Task
        The env's declared task (``env.unwrapped.task``); the PID flies to its target.
    scale : float
        Half-width of the uniform noise on each motor command.
    **pid_kwargs
        :class:`PIDHover` parameters. ``ki_z`` defaults to 0 here, which makes
        the policy memoryless between calls to ``reset`` (the ``authority``
        must match the env's).

    Example
    -------
    >>> env = gym.make("rkmpc_bench/Quadrotor-v0")               # doctest: +SKIP
    >>> env.reset(seed=0)                                        # doctest: +SKIP
    >>> policy = make_hover_exploration(env.unwrapped.task, 0.3)  # doctest: +SKIP
    >>> data = collect(env, 5, 40, seed=0, policy=policy)         # doctest: +SKIP
    """
    pid_kwargs.setdefault("ki_z", 0.0)
    controller = PIDHover(**pid_kwargs)
    controller.reset(None, task)
    return HoverExploration(controller, scale)
