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

__all__ = ["CONTROLLERS", "resolve_controller", "make_controller", "accepted_parameters"]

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


def accepted_parameters(cls: type) -> list[str]:
    """Keyword parameters a controller class accepts, following ``**kwargs`` up its bases."""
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
    return names


def make_controller(name: str, params: dict | None = None, defaults: dict | None = None) -> Controller:
    """Instantiate a controller; a bad parameter raises ``ValueError`` naming it.

    ``params`` must all be accepted by the class; ``defaults`` (a config's
    ``controller_defaults``) are passed only where the class accepts them.
    """
    cls = resolve_controller(name)
    allowed = accepted_parameters(cls)
    params = dict(params or {})
    for key in params:
        if key not in allowed:
            raise ValueError(f"controller {name!r}: unknown parameter {key!r}; allowed: {allowed}")
    merged = {k: v for k, v in (defaults or {}).items() if k in allowed}
    merged.update(params)
    return cls(**merged)
