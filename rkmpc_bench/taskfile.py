"""``task.json``: the task a results folder was run on, readable without the env.

Every run (:func:`rkmpc_bench.runner.run_experiment`) and every sweep
(:func:`rkmpc_bench.sweep.run_sweep`) writes ``task.json`` into its results
folder, with the tables: what each scenario's env declared to the controllers
(:class:`rkmpc_bench.task.Task`) after ``reset`` with the scenario's initial
state and target. A report (:mod:`rkmpc_bench.report`) reads it instead of
rebuilding the env, so it works where the env's package is not installed.

Schema (``format`` 1)::

    {"format": 1,
     "written_by": "run",            # "sweep", or "rkmpc-bench task" (rebuilt from config.yaml later)
     "rkmpc_bench": "0.1.0",         # the package version that wrote it
     "env": "rkmpc_bench/Duffing-v0",
     "env_kwargs": {...},            # the experiment's env.kwargs
     "scenarios": {
        "<scenario>": {
          "env_kwargs": {...},       # the env arguments of this scenario (its env_kwargs over the experiment's)
          "P": [[...]], "q": [...],  # state constraints P x <= q
          "H": [[...]], "g": [...],  # input constraints H u <= g, in action units
          "target": [...], "dt": 0.1,
          "state_names": [...], "input_names": [...],
          "state_units": [...] or null, "input_units": [...] or null,   # null: the task declares none
          "uncertainty": {...}}}}    # the task's declared uncertainty ({} when none), see envs/_uncertainty.py

A sweep's file has the same keys except that ``env``, ``env_kwargs`` and
``scenarios`` sit under ``"points": {"<point_id>": {...}}``, one entry per grid
point (a grid may change the env's arguments or the scenarios).

The values are plain JSON. The task's validation keeps ``q``, ``g`` and
``target`` finite; a non-finite entry elsewhere would be written as
``Infinity`` / ``NaN`` (which Python's ``json`` reads back).

``rkmpc-bench task FOLDER`` adds the file to a folder written before it
existed (:func:`rebuild_task_file`): it rebuilds the task from ``config.yaml``
with the env as installed now, and says so (``written_by``).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from .io import jsonable, write_text_atomic
from .sweep_spec import expand_sweep

__all__ = ["TASK_FILE", "TASK_FORMAT", "task_entry", "scenario_tasks", "experiment_record", "sweep_record",
           "write_task_file", "read_task_file", "tasks_by_scenario", "record_from_config", "rebuild_task_file",
           "add_cli"]

#: The file's name in a results folder.
TASK_FILE = "task.json"
#: Version of the schema above.
TASK_FORMAT = 1

_ENTRY_KEYS = ("P", "q", "H", "g", "target", "dt", "state_names", "input_names")


def _plain(array) -> list:
    """A float array as nested lists, ``-0.0`` written as ``0.0``."""
    return (np.asarray(array, dtype=float) + 0.0).tolist()


def task_entry(task, env_kwargs: Mapping | None = None) -> dict:
    """One scenario's entry of ``task.json``: the fields of ``task`` as plain data.

    Parameters
    ----------
    task : rkmpc_bench.task.Task
        The declared task (after the scenario's ``reset``).
    env_kwargs : mapping, optional
        The env arguments it was made with.

    Returns
    -------
    dict
        The keys of the module docstring's scenario entry.
    """
    units = {name: None if getattr(task, name, None) is None else list(getattr(task, name))
             for name in ("state_units", "input_units")}
    return {
        "env_kwargs": jsonable(dict(env_kwargs or {})),
        **{key: _plain(getattr(task, key)) for key in ("P", "q", "H", "g", "target")},
        "dt": float(task.dt),
        "state_names": [str(s) for s in task.state_names],
        "input_names": [str(s) for s in task.input_names],
        **units,
        "uncertainty": jsonable(dict(getattr(task, "uncertainty", None) or {})),
    }


def scenario_tasks(env_id: str, env_kwargs: Mapping, scenarios: Iterable[Mapping], cache: dict | None = None) -> dict:
    """The entry (:func:`task_entry`) of every scenario, each from its own env after its ``reset``.

    Parameters
    ----------
    env_id : str
        A gymnasium id (``"module:EnvId"`` allowed, as :func:`gymnasium.make` takes it).
    env_kwargs : mapping
        The experiment's env arguments.
    scenarios : iterable of mapping
        Scenarios as in ``config.yaml`` (``name``, ``initial_state``, ``target``, ``env_kwargs``).
    cache : dict, optional
        Entries already built, by env id, arguments and reset options (a sweep's points share them).

    Returns
    -------
    dict
        Scenario name -> entry, in the scenarios' order.
    """
    import gymnasium as gym

    import rkmpc_bench  # noqa: F401  (registers the suite's envs)

    cache = {} if cache is None else cache
    out = {}
    for sc in scenarios:
        kwargs = {**dict(env_kwargs or {}), **dict(sc.get("env_kwargs") or {})}
        options = {k: sc[k] for k in ("initial_state", "target") if sc.get(k) is not None}
        key = json.dumps(jsonable([env_id, kwargs, options]), sort_keys=True)
        if key not in cache:
            env = gym.make(env_id, disable_env_checker=True, **kwargs)
            try:
                env.reset(seed=0, options=options)
                cache[key] = task_entry(env.get_wrapper_attr("task"), kwargs)
            finally:
                env.close()
        out[str(sc["name"])] = cache[key]
    return out


def _header(written_by: str) -> dict:
    from . import __version__

    return {"format": TASK_FORMAT, "written_by": written_by, "rkmpc_bench": __version__}


def _point(config: Mapping, cache: dict | None) -> dict:
    env = config.get("env") or {}
    env_id, kwargs = str(env.get("id")), dict(env.get("kwargs") or {})
    return {"env": env_id, "env_kwargs": jsonable(kwargs),
            "scenarios": scenario_tasks(env_id, kwargs, config.get("scenarios") or [], cache)}


def experiment_record(config: Mapping, written_by: str = "run") -> dict:
    """The ``task.json`` of one experiment.

    Parameters
    ----------
    config : mapping
        The resolved config: :meth:`rkmpc_bench.config.Experiment.to_dict`, or a
        run folder's ``config.yaml`` (the same mapping).
    written_by : str
        Who writes it (``"run"``, ``"rkmpc-bench task"``).
    """
    return {**_header(written_by), **_point(config, None)}


def sweep_record(points: Iterable[tuple[str, Mapping]], written_by: str = "sweep") -> dict:
    """The ``task.json`` of a sweep: one :func:`experiment_record` body per grid point.

    Parameters
    ----------
    points : iterable of (point_id, config)
        Each point's id and resolved config (:meth:`~rkmpc_bench.config.Experiment.to_dict`).
    written_by : str
        Who writes it.
    """
    cache: dict = {}
    return {**_header(written_by), "points": {str(pid): _point(cfg, cache) for pid, cfg in points}}


def write_task_file(folder, record: Mapping) -> Path:
    """Write ``record`` as ``folder/task.json`` (atomically: a crash leaves the old file or the new one)."""
    path = Path(folder) / TASK_FILE
    write_text_atomic(path, json.dumps(record, indent=1, sort_keys=False) + "\n")
    return path


def _check_entry(entry, where: str) -> None:
    if not isinstance(entry, Mapping):
        raise ValueError(f"{where}: expected a mapping, got {type(entry).__name__}")
    missing = [k for k in _ENTRY_KEYS if k not in entry]
    if missing:
        raise ValueError(f"{where}: lacks {', '.join(missing)}")
    n, m = len(entry["state_names"]), len(entry["input_names"])
    P, H = np.asarray(entry["P"], dtype=float), np.asarray(entry["H"], dtype=float)
    if P.size and (P.ndim != 2 or P.shape[1] != n or P.shape[0] != len(entry["q"])):
        raise ValueError(f"{where}: P has shape {P.shape}, not (len(q), {n})")
    if H.size and (H.ndim != 2 or H.shape[1] != m or H.shape[0] != len(entry["g"])):
        raise ValueError(f"{where}: H has shape {H.shape}, not (len(g), {m})")
    if len(entry["target"]) != n:
        raise ValueError(f"{where}: target has {len(entry['target'])} entries for {n} states")
    for key, size in (("state_units", n), ("input_units", m)):
        units = entry.get(key)
        if units is not None and len(units) != size:
            raise ValueError(f"{where}: {key} has {len(units)} entries for {size} names")


def read_task_file(folder) -> dict | None:
    """``folder/task.json`` checked against the schema, or ``None`` when the folder has none.

    Raises
    ------
    ValueError
        Naming the file and what is wrong, when it does not parse or does not
        follow the schema of the module docstring.
    """
    path = Path(folder) / TASK_FILE
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(record, dict) or record.get("format") != TASK_FORMAT:
        got = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise ValueError(f"{path}: expected a task.json of format {TASK_FORMAT}, got format {got!r}")
    bodies = record.get("points") if "points" in record else {"": record}
    if not isinstance(bodies, Mapping):
        raise ValueError(f"{path}: points: expected a mapping of point id -> task")
    for pid, body in bodies.items():
        where = f"{path}: points.{pid}" if pid else str(path)
        scenarios = body.get("scenarios") if isinstance(body, Mapping) else None
        if not isinstance(scenarios, Mapping):
            raise ValueError(f"{where}: scenarios: expected a mapping of scenario name -> task")
        for name, entry in scenarios.items():
            _check_entry(entry, f"{where}.scenarios.{name}")
    return record


def _task_only(entry: Mapping) -> dict:
    """An entry without the env arguments it was made with (a grid over, say, a model parameter changes those
    but not the task)."""
    return {k: v for k, v in entry.items() if k != "env_kwargs"}


def tasks_by_scenario(record: Mapping) -> tuple[str, dict, list[str]]:
    """``(env id, scenario name -> entry, notes)`` of a ``task.json`` record (:func:`read_task_file`).

    For a sweep, a scenario's entry is the one of the first point that has the
    scenario; when the points' tasks of a scenario differ (a grid over the
    env's box or target), a note says so and which point's entry is used.
    """
    if "points" not in record:
        return str(record.get("env", "?")), dict(record["scenarios"]), []
    chosen: dict = {}
    source: dict = {}
    differ: dict = {}
    bodies = list(record["points"].items())
    env_id = str(bodies[0][1].get("env", "?")) if bodies else "?"
    for pid, body in bodies:
        for name, entry in body["scenarios"].items():
            if name not in chosen:
                chosen[name], source[name] = entry, pid
            elif _task_only(entry) != _task_only(chosen[name]):
                differ.setdefault(name, pid)
    notes = [f"The task of scenario `{name}` differs between the sweep's points (e.g. `{source[name]}` and "
             f"`{pid}`); the figures draw the bounds and target of point `{source[name]}`."
             for name, pid in differ.items()]
    return env_id, chosen, notes


def _sweep_points(config: Mapping) -> list[tuple[str, dict]]:
    """A sweep folder's points and their resolved configs, expanded again from its ``config.yaml``."""
    raw = {**dict(config.get("base_config") or {}), "sweep": dict(config.get("sweep") or {})}
    sweep = expand_sweep(raw, default_name=str(config.get("name") or "sweep"))
    recorded = [p.get("point_id") for p in config.get("points") or []]
    ids = [p.point_id for p in sweep.points]
    if recorded and recorded != ids:
        raise ValueError(f"config.yaml's points {recorded} do not match its grid expanded again ({ids})")
    return [(p.point_id, p.experiment.to_dict()) for p in sweep.points]


def record_from_config(config: Mapping, written_by: str) -> dict:
    """The ``task.json`` record of a results folder rebuilt from its ``config.yaml`` (run or sweep).

    The envs are made and reset as the run made them, with the env code as
    installed now. Raises whatever making the envs raises (an env that
    cannot be imported, arguments it no longer takes).
    """
    if (config.get("run") or {}).get("kind") == "sweep" or "base_config" in config:
        return sweep_record(_sweep_points(config), written_by)
    if not isinstance(config.get("env"), Mapping) or not config["env"].get("id"):
        raise ValueError("config.yaml names no env (env.id)")
    return experiment_record(config, written_by)


def rebuild_task_file(folder, overwrite: bool = False) -> Path:
    """Add ``task.json`` to a results folder from its ``config.yaml``, under the folder's lock.

    The task is rebuilt with the env as installed now (``written_by: "rkmpc-bench task"``
    records that it was not written by the run itself): the envs of the
    config's scenarios are made and reset as the run made them.

    Parameters
    ----------
    folder : path
        A folder written by ``rkmpc-bench run`` or ``rkmpc-bench sweep``.
    overwrite : bool
        Replace an existing ``task.json`` (else it is an error).

    Raises
    ------
    ValueError
        When the folder or its ``config.yaml`` is missing or unreadable, when it
        already has ``task.json`` and not ``overwrite``, or when the env cannot
        be made (the message says why).
    """
    import yaml

    from .outdir import FolderLock

    folder = Path(folder)
    cfg_path = folder / "config.yaml"
    if not cfg_path.is_file():
        raise ValueError(f"results folder {str(folder)!r} has no config.yaml to rebuild the task from")
    with FolderLock(folder):   # not while a run or a sweep replaces the folder
        if (folder / TASK_FILE).exists() and not overwrite:
            raise ValueError(f"{folder / TASK_FILE} exists already (--overwrite rebuilds it)")
        try:
            config = yaml.safe_load(cfg_path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise ValueError(f"{cfg_path}: not valid YAML: {exc}") from None
        if not isinstance(config, dict):
            raise ValueError(f"{cfg_path}: not a mapping")
        try:
            record = record_from_config(config, "rkmpc-bench task")
        except Exception as exc:   # an env that cannot be made here: say which and why
            raise ValueError(f"cannot rebuild the task of {str(folder)!r} from config.yaml: "
                             f"{type(exc).__name__}: {exc}") from exc
        return write_task_file(folder, record)


def cmd_task(args) -> int:
    """``rkmpc-bench task FOLDER [--overwrite]``."""
    import sys

    try:
        path = rebuild_task_file(args.results_dir, overwrite=args.overwrite)
    except ValueError as exc:
        print(f"rkmpc-bench task: {exc}", file=sys.stderr)
        return 2
    print(f"task: {path}")
    return 0


def add_cli(subparsers) -> None:
    """Add the ``task`` subcommand to an argparse subparsers object."""
    p = subparsers.add_parser(
        "task", help="add task.json to a results folder written without one, rebuilt from its config.yaml",
        description="Write task.json (the task of every scenario: P, q, H, g, target, dt, names, units, declared "
                    "uncertainty) into a results folder that predates it, rebuilt from the folder's config.yaml "
                    "with the env as installed now (recorded as written_by: rkmpc-bench task). Runs and sweeps "
                    "write task.json themselves; `rkmpc-bench report` reads it instead of rebuilding the env.")
    p.add_argument("results_dir", metavar="RESULTS_DIR", help="a folder written by `rkmpc-bench run` or `sweep`")
    p.add_argument("--overwrite", action="store_true", help="replace an existing task.json")
    p.set_defaults(func=cmd_task)
