"""rkmpc-bench: a gymnasium-compatible safe-control benchmark suite built around Robust Koopman MPC.

Importing the package registers its environments with gymnasium::

    import gymnasium as gym
    import rkmpc_bench
    env = gym.make("rkmpc_bench/Duffing-v0")

``gymnasium.register_envs(rkmpc_bench)`` works too (it only needs the import).
"""
from __future__ import annotations

from .envs import register_envs as _register_envs
from .task import Task, box_polytope

__version__ = "0.1.0"
__all__ = ["Task", "box_polytope", "TaskWrapper", "TrueModel", "Controller", "StepStats", "load_config",
           "run_experiment", "make_env", "__version__"]

#: The rest of the public API, imported on first use (so ``import rkmpc_bench`` stays light).
_LAZY = {
    "TaskWrapper": "rkmpc_bench.wrappers",
    "TrueModel": "rkmpc_bench.true_model",
    "Controller": "rkmpc_bench.controllers.base",
    "StepStats": "rkmpc_bench.controllers.base",
    "load_config": "rkmpc_bench.config",
    "run_experiment": "rkmpc_bench.runner",
    "make_env": "rkmpc_bench.config",
}

_register_envs()


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'rkmpc_bench' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)


def __dir__():
    return sorted(set(globals()) | set(__all__))
