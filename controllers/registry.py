"""Controllers by name, or any class by ``"module:Class"``.

The registry is a constant table of import paths, so importing the suite
imports no controller and holds no mutable global state. A config names a
controller either by a registered name (``rkmpc_bench list`` prints them) or
by ``"package.module:ClassName"`` for a user's own subclass of
:class:`~rkmpc_bench.controllers.base.Controller`.
"""
from __future__ import annotations

import importlib
import inspect

from .base import Controller

__all__ = ["CONTROLLERS", "LEGACY_SOLVER_OPTIONS", "resolve_controller", "make_controller", "accepted_parameters"]

CONTROLLERS: dict[str, str] = {
    "nominal-kmpc": "rkmpc_bench.controllers.nominal:NominalKoopmanMPC",
    "rkmpc-paper": "rkmpc_bench.controllers.rkmpc_paper:PaperRobustKoopmanMPC",
    "rkmpc": "rkmpc_bench.controllers.rkmpc:RobustKoopmanMPC",
    "rkmpc-qp": "rkmpc_bench.controllers.rkmpc_qp:QPRobustKoopmanMPC",
    "zero": "rkmpc_bench.controllers.simple:ZeroInput",
    "pid-hover": "rkmpc_bench.controllers.pid_hover:PIDHover",
    "oracle-nmpc": "rkmpc_bench.controllers.oracle_nmpc:OracleNMPC",
}


def resolve_controller(name: str) -> type:
    """The controller class for a registered ``name`` or a ``"module:Class"`` path."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"controller name: expected a non-empty string, got {name!r}")
    path = CONTROLLERS.get(name, name)
    if ":" not in path:
        raise ValueError(
            f"controller name: unknown controller {name!r}; registered: {sorted(CONTROLLERS)}, "
            "or give 'module:Class'"
        )
    module_name, _, cls_name = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"controller name: cannot import module {module_name!r} for {name!r}: {exc}") from exc
    cls = getattr(module, cls_name, None)
    if cls is None or not inspect.isclass(cls) or not issubclass(cls, Controller):
        raise ValueError(f"controller name: {path!r} is not a Controller subclass")
    return cls


#: Parameters of configs written before a controller's solver and its settings became one object
#: (:class:`~controllers.solvers.SolverSettings`; the ``config.yaml`` of the committed results folders hold
#: them): ``solver_options: X`` is read as ``solver: {name: <the solver given>, options: X}`` (the
#: controller's default solver when none is given), ``qp_solver_options`` likewise for ``qp_solver``.
LEGACY_SOLVER_OPTIONS = {"solver_options": "solver", "qp_solver_options": "qp_solver"}


def accepted_parameters(cls: type, legacy: bool = False) -> list[str]:
    """Keyword parameters a controller class accepts, following ``**kwargs`` up its bases.

    ``legacy``: also the :data:`LEGACY_SOLVER_OPTIONS` keys that the class's parameters stand in for.
    """
    names: list[str] = []
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters.values()
        names += [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                  and p.name != "self" and p.name not in names]
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    if legacy:
        names += [old for old, new in LEGACY_SOLVER_OPTIONS.items() if new in names and old not in names]
    return names


def _merge_legacy_solver_options(params: dict, allowed: list[str], name: str) -> dict:
    """``params`` with each :data:`LEGACY_SOLVER_OPTIONS` key folded into the solver settings it belongs to."""
    out = dict(params)
    for old, new in LEGACY_SOLVER_OPTIONS.items():
        if old not in out or old in allowed:
            continue
        options = out.pop(old)
        if new not in out:
            out[new] = {"options": options}          # the controller's default solver, with these options
        elif out[new] is None:
            pass                                     # no such solver: its options never applied
        elif isinstance(out[new], str):
            out[new] = {"name": out[new], "options": options}
        elif isinstance(out[new], dict) and "options" not in out[new]:
            out[new] = {**out[new], "options": options}
        else:
            raise ValueError(f"controller {name!r}: {old} and {new} both give the solver's options; "
                             f"give them once, as {new}: {{name: ..., options: {{...}}}}")
    return out


def make_controller(name: str, params: dict | None = None, defaults: dict | None = None) -> Controller:
    """Instantiate a controller; a bad parameter raises ``ValueError`` naming it.

    ``params`` must all be accepted by the class; ``defaults`` (a config's
    ``controller_defaults``) are passed only where the class accepts them.
    """
    cls = resolve_controller(name)
    allowed = accepted_parameters(cls)
    readable = accepted_parameters(cls, legacy=True)
    params = dict(params or {})
    for key in params:
        if key not in readable:
            raise ValueError(f"controller {name!r}: unknown parameter {key!r}; allowed: {allowed}")
    merged = {k: v for k, v in (defaults or {}).items() if k in readable}
    merged.update(params)
    return cls(**_merge_legacy_solver_options(merged, allowed, name))
