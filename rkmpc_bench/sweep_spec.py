"""What a sweep is: a base config, its ``sweep:`` grid and the validated experiment of every grid point.

:func:`expand_sweep` splits a raw config into its base and its grid (``sweep:
{grid: {path: [values]}, groups: {...}}``), applies every combination of the
grid's values at its paths (:func:`set_path`: dotted keys, ``[i]`` list
indices and ``[name=...]`` selections) and parses and validates each point
as an experiment, naming the point and the path when one is invalid;
:func:`load_sweep` reads one from a file, a shipped name or a mapping. Running
a sweep (jobs, executors, shards, merged tables) is :mod:`rkmpc_bench.sweep`'s;
the results' ``task.json`` (:mod:`rkmpc_bench.taskfile`) expands a folder's
grid again from here, without the runner.
"""
from __future__ import annotations

import copy
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import ConfigError, Experiment, config_path, parse_experiment, read_config_file, validate_experiment

__all__ = ["Sweep", "SweepPoint", "expand_sweep", "load_sweep", "set_path", "canonical_json", "RESERVED_COLUMNS"]

RESERVED_COLUMNS = {"point_id", "run_id", "env", "controller", "scenario", "seed", "t", "k"}


# ------------------------------------------------------------------ config


@dataclass(frozen=True)
class SweepPoint:
    """One point of the grid: its id, the values of the grid paths, its experiment."""

    point_id: str
    params: dict
    experiment: Experiment

    def columns(self) -> dict:
        """The grid values as table cells (lists and mappings as canonical JSON)."""
        return {path: _cell(v) for path, v in self.params.items()}


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: the base experiment, the grid and its points (in grid order)."""

    name: str
    base: Experiment  # the first point (its name and output are the sweep's)
    grid: dict
    points: tuple[SweepPoint, ...]
    base_config: dict = field(default_factory=dict)  # the raw config without `sweep:`
    groups: dict = field(default_factory=dict)  # report groups: name -> scenario names (figures pool them)

    @property
    def param_columns(self) -> list[str]:
        return list(self.grid)

    def output_dir(self) -> Path:
        return self.base.output_dir()


def _cell(value):
    if isinstance(value, (list, tuple, dict)):
        return canonical_json(value)
    return value


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"not JSON serialisable: {obj!r}")


def canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)


_TOKEN = re.compile(r"\[([^\]]*)\]|([^.\[\]]+)")


def _tokens(path: str) -> list[tuple[str, str]]:
    """``a.b[0].c[*]`` -> ``[("key","a"), ("key","b"), ("sel","0"), ("key","c"), ("sel","*")]``."""
    if not isinstance(path, str) or not path or path.startswith(".") or path.endswith(".") or ".." in path:
        raise ConfigError(f"sweep.grid.{path}: not a dotted path like 'data.trajectories'")
    out, pos = [], 0
    while pos < len(path):
        if path[pos] == "." and pos > 0:
            pos += 1
        m = _TOKEN.match(path, pos)
        if m is None:
            raise ConfigError(f"sweep.grid.{path}: cannot parse the path at {path[pos:]!r}")
        out.append(("sel", m.group(1).strip()) if m.group(1) is not None else ("key", m.group(2)))
        pos = m.end()
    return out


def _select(items: list, sel: str, rest: list, path: str, where: str) -> tuple[list[int], list]:
    """Indices of the list items ``sel`` picks (plus the tokens it consumed beyond the first)."""
    if sel == "*":
        return list(range(len(items))), rest
    if re.fullmatch(r"-?\d+", sel):
        i = int(sel)
        if not -len(items) <= i < len(items):
            raise ConfigError(f"sweep.grid.{path}: {where} has {len(items)} items, no index {i}")
        return [i % len(items)], rest

    def ident(item, key):
        if isinstance(item, str):
            return item if key == "name" else None
        if isinstance(item, dict):
            return item.get(key, item.get("name") if key == "label" else None)
        return None

    # a label may itself contain dots ("mypkg.mod:Cls"): try the longest match first
    keys = [sel] + [t for _, t in itertools.takewhile(lambda tk: tk[0] == "key", rest)]
    for n in range(len(keys), 0, -1):
        name = ".".join(keys[:n])
        for key in ("label", "name"):
            hits = [i for i, item in enumerate(items) if ident(item, key) == name]
            if hits:
                return hits, rest[n - 1:]
    known = sorted({str(ident(it, "label")) for it in items})
    raise ConfigError(f"sweep.grid.{path}: {where} has no item with label or name {sel!r}; known: {known}")


def _targets(node, tokens: list, path: str, where: str = "config") -> list[tuple[Any, Any]]:
    """The (container, key) pairs a path addresses in ``node``; creates missing mappings."""
    kind, tok = tokens[0]
    rest = tokens[1:]
    if isinstance(node, list):
        idx, rest = _select(node, tok, rest, path, where)
        out = []
        for i in idx:
            if rest and isinstance(node[i], str):  # "- nominal-kmpc" shorthand
                node[i] = {"name": node[i]}
            out.extend([(node, i)] if not rest else _targets(node[i], rest, path, f"{where}[{i}]"))
        return out
    if kind == "sel":
        raise ConfigError(f"sweep.grid.{path}: {where} is not a list, cannot select [{tok}] in it")
    if not isinstance(node, dict):
        raise ConfigError(f"sweep.grid.{path}: {where} is {node!r}, not a mapping; cannot set {tok!r} in it")
    if not rest:
        return [(node, tok)]
    child = node.get(tok)
    if child is None:
        child = node[tok] = {}
    elif isinstance(child, str) and where == "config" and tok == "env":  # "env: <id>" shorthand
        child = node[tok] = {"id": child}
    return _targets(child, rest, path, tok if where == "config" else f"{where}.{tok}")


def set_path(raw: dict, path: str, value) -> None:
    """Set ``value`` (deep-copied) at every place ``path`` addresses in the raw config ``raw``."""
    for container, key in _targets(raw, _tokens(path), path):
        container[key] = copy.deepcopy(value)


def _apply(base_raw: dict, assignments: dict) -> dict:
    raw = copy.deepcopy(base_raw)
    for path, value in assignments.items():
        set_path(raw, path, value)
    return raw


def _build_point(raw: dict, name: str) -> Experiment:
    exp = parse_experiment(raw, default_name=name)
    validate_experiment(exp)
    return exp


def expand_sweep(raw: dict, default_name: str = "sweep") -> Sweep:
    """Split ``raw`` into the base config and its ``sweep:`` grid; parse and validate every point.

    ``raw`` is not modified. A config without ``sweep:`` is a sweep of one point.
    """
    if not isinstance(raw, dict):
        raise ConfigError(f"config: expected a mapping, got {raw!r}")
    base_raw = copy.deepcopy(raw)
    spec = base_raw.pop("sweep", None) or {}
    if not isinstance(spec, dict):
        raise ConfigError(f"sweep: expected a mapping with a `grid`, got {spec!r}")
    for key in spec:
        if key not in ("grid", "groups"):
            raise ConfigError(f"sweep.{key}: unknown key (value {spec[key]!r}); allowed keys: ['grid', 'groups']")
    groups = spec.get("groups") or {}
    if not isinstance(groups, dict) or not all(
            isinstance(v, list) and v and all(isinstance(n, str) for n in v) for v in groups.values()):
        raise ConfigError(f"sweep.groups: expected a mapping of group name -> list of scenario names, got {groups!r}")
    grid = spec.get("grid") or {}
    if not isinstance(grid, dict):
        raise ConfigError(f"sweep.grid: expected a mapping of path -> list of values, got {grid!r}")
    for path, values in grid.items():
        if not isinstance(path, str):
            raise ConfigError(f"sweep.grid.{path}: a path must be a string")
        if path in RESERVED_COLUMNS:
            raise ConfigError(f"sweep.grid.{path}: the name clashes with a table column; sweep a config field")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"sweep.grid.{path}: expected a non-empty list of values, got {values!r}")
        canon = [canonical_json(v) for v in values]
        if len(set(canon)) != len(canon):
            raise ConfigError(f"sweep.grid.{path}: duplicate values in {values!r}")
        set_path(copy.deepcopy(base_raw), path, values[0])  # structural check of the path itself

    combos = list(itertools.product(*grid.values()))
    width = max(3, len(str(len(combos) - 1)))
    points = []
    for i, combo in enumerate(combos):
        assignments = dict(zip(grid, combo))
        try:
            exp = _build_point(_apply(base_raw, assignments), default_name)
        except ConfigError as exc:
            raise _blame(base_raw, assignments, default_name, exc) from exc
        points.append(SweepPoint(f"p{i:0{width}d}", assignments, exp))
    for path in grid:
        _check_reaches_a_controller(path, points[0].experiment)
    base = points[0].experiment
    known = [sc.name for sc in base.scenarios]
    for gname, names in groups.items():
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ConfigError(f"sweep.groups.{gname}: unknown scenarios {unknown}; the config's scenarios are {known}")
    return Sweep(name=base.name, base=base, grid=dict(grid), points=tuple(points), base_config=base_raw,
                 groups={str(k): list(v) for k, v in groups.items()})


def _check_reaches_a_controller(path: str, exp: Experiment) -> None:
    """``controller_defaults.<key>`` is passed only to controllers that accept ``<key>`` and do not set it
    in their own ``params``; a grid path that reaches none of them would sweep nothing."""
    tokens = _tokens(path)
    if len(tokens) < 2 or tokens[0] != ("key", "controller_defaults"):
        return
    key = tokens[1][1]
    from .controllers import registry

    accepted = getattr(registry, "accepted_parameters", None)
    if accepted is None:
        return
    reached = [c.label for c in exp.controllers
               if key in accepted(registry.resolve_controller(c.name), legacy=True) and key not in c.params]
    if not reached:
        raise ConfigError(f"sweep.grid.{path}: no controller uses the default {key!r} (none accepts it, "
                          f"or each sets it in its own params), so the sweep would change nothing")


def _blame(base_raw, assignments, default_name, exc) -> ConfigError:
    """A ConfigError naming the grid path whose value breaks the config, if one alone does."""
    if not assignments:
        return exc
    for path, value in assignments.items():
        try:
            _build_point(_apply(base_raw, {path: value}), default_name)
        except ConfigError as single:
            return ConfigError(f"sweep.grid.{path}: value {value!r} gives an invalid config: {single}")
    where = ", ".join(f"{p}={v!r}" for p, v in assignments.items())
    return ConfigError(f"sweep.grid: the point ({where}) gives an invalid config: {exc}")


def load_sweep(source) -> Sweep:
    """A :class:`Sweep` from a YAML path, a shipped config name, a raw mapping or a Sweep."""
    if isinstance(source, Sweep):
        return source
    if isinstance(source, dict):
        return expand_sweep(source)
    path = config_path(source)
    return expand_sweep(read_config_file(path), default_name=path.stem)
