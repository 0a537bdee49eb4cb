"""What a report reads from a results folder: its tables and its task.

:func:`load_results` reads the tables that :func:`rkmpc_bench.runner.run_experiment`
wrote (``config.yaml``, ``steps.csv``, ``episodes.csv``, ``summary.csv``, and
optionally ``plans.csv``, ``scenarios.csv`` and ``versions.json``) into a
:class:`Results`, refusing a table that is cut short or does not belong with
the others. :func:`task_info` gives the folder's task as a :class:`TaskInfo`.

The task (constraint bounds, targets, sampling time, state names and units,
declared uncertainty) comes from the folder's ``task.json``
(:mod:`rkmpc_bench.taskfile`), one per scenario, so the env's package need not
be importable. A folder written before ``task.json`` existed has its task
rebuilt from ``config.yaml`` by making the envs as the run made them, and the
report says so; when that fails too, it says what it lacks (bounds, sampling
time, targets) and takes the state names from the tables. The rows of ``P``
that are (scaled) unit vectors give per-state lower/upper bounds; rows that
are not give no drawn bound.
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

__all__ = ["Results", "load_results", "read_table", "SUMMARY_KEYS", "TaskInfo", "task_info", "box_bounds"]

_REQUIRED = ("config.yaml", "steps.csv", "episodes.csv", "summary.csv")
#: The columns that identify a row of summary.csv.
SUMMARY_KEYS = ("env", "controller", "scenario")


# ----------------------------------------------------------------------------
# loading
# ----------------------------------------------------------------------------
@dataclass
class Results:
    """The tables and metadata of one results folder."""

    path: Path
    config: dict
    steps: pd.DataFrame
    episodes: pd.DataFrame
    summary: pd.DataFrame
    plans: pd.DataFrame | None      # None: plans.csv missing
    versions: dict | None           # None: versions.json missing
    scenarios: pd.DataFrame | None = None  # None: scenarios.csv (the certificates) missing


def read_table(path: Path) -> pd.DataFrame:
    """A table of a results folder; ``ValueError`` naming the file if it is cut short or does not parse.

    Every table is written whole and ends with a newline, so one that does not
    was cut short (a copy interrupted, a full disk); one that pandas cannot
    parse is refused the same way, rather than reported on as if complete.
    """
    with open(path, "rb") as fh:
        fh.seek(0, 2)
        size = fh.tell()
        if size:
            fh.seek(-1, 2)
            if fh.read(1) != b"\n":
                raise ValueError(f"results folder {str(path.parent)!r}: {path.name} is truncated (its last line "
                                 "is cut short); rerun the experiment or restore the file")
    try:
        return pd.read_csv(path, keep_default_na=True)
    except pd.errors.EmptyDataError:
        return pd.DataFrame()
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ValueError(f"results folder {str(path.parent)!r}: {path.name} does not parse "
                         f"({' '.join(str(exc).split())})") from None


def _check_consistent(path: Path, steps: pd.DataFrame, episodes: pd.DataFrame) -> None:
    """``ValueError`` unless every run of ``steps.csv`` has its row in ``episodes.csv``, with as many step rows
    as that row's ``steps`` + 1 (t = 0..T): tables from different runs, or one cut at a line end, disagree."""
    if steps.empty or "run_id" not in steps:
        return
    where = f"results folder {str(path)!r}"
    if "run_id" not in episodes:
        raise ValueError(f"{where}: episodes.csv has no run_id column, so its rows cannot be matched to steps.csv")
    counts = steps.groupby("run_id", sort=False).size()
    known = set(episodes["run_id"].astype(str))
    missing = [r for r in counts.index.astype(str) if r not in known]
    if missing:
        raise ValueError(f"{where}: episodes.csv lacks the rows of {len(missing)} run(s) that steps.csv has "
                         f"(e.g. {missing[0]!r}); the tables do not belong together")
    if "steps" not in episodes:
        return
    expected = episodes.set_index(episodes["run_id"].astype(str))["steps"]
    for run_id, n_rows in counts.items():
        n_steps = expected.get(str(run_id))
        if n_steps is not None and pd.notna(n_steps) and int(n_rows) != int(n_steps) + 1:
            raise ValueError(f"{where}: steps.csv has {int(n_rows)} rows for run {str(run_id)!r} but episodes.csv "
                             f"records {int(n_steps)} steps (t = 0..{int(n_steps)}); steps.csv is truncated or "
                             "from another run")


def load_results(results_dir) -> Results:
    """Read a results folder; ``ValueError`` naming the folder and file when one is missing."""
    path = Path(results_dir)
    if not path.is_dir():
        raise ValueError(f"results folder {str(results_dir)!r} does not exist or is not a folder")
    missing = [name for name in _REQUIRED if not (path / name).is_file()]
    if missing:
        raise ValueError(
            f"results folder {str(results_dir)!r} lacks {', '.join(missing)} "
            f"(a folder written by `rkmpc-bench run` holds {', '.join(_REQUIRED)})")
    try:
        config = yaml.safe_load((path / "config.yaml").read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"results folder {str(results_dir)!r}: config.yaml is not valid YAML: {exc}") from exc
    if not isinstance(config, dict):
        raise ValueError(f"results folder {str(results_dir)!r}: config.yaml is not a mapping")
    versions = None
    if (path / "versions.json").is_file():
        try:
            versions = json.loads((path / "versions.json").read_text())
        except json.JSONDecodeError:
            versions = None
    plans = read_table(path / "plans.csv") if (path / "plans.csv").is_file() else None
    scenarios = read_table(path / "scenarios.csv") if (path / "scenarios.csv").is_file() else None
    steps, episodes = read_table(path / "steps.csv"), read_table(path / "episodes.csv")
    for df in (steps, episodes, plans):
        # a sweep over several points repeats run ids (scenario/controller/seed) once per point
        if df is not None and "point_id" in df and "run_id" in df and df["point_id"].nunique() > 1:
            df["run_id"] = df["point_id"].astype(str) + "/" + df["run_id"].astype(str)
    _check_consistent(path, steps, episodes)
    return Results(path, config, steps, episodes, read_table(path / "summary.csv"), plans, versions, scenarios)


# ----------------------------------------------------------------------------
# the task: bounds, targets, state names, dt
# ----------------------------------------------------------------------------
@dataclass
class TaskInfo:
    """What the report needs from the declared task (``task.json``, else rebuilt from config.yaml).

    ``P, q`` and the bounds are those of the first scenario; :meth:`for_scenario`
    gives another scenario's. ``source`` is ``"task.json"``, ``"config.yaml"``
    (rebuilt by making the envs) or ``"tables"`` (neither: no bounds).
    """

    env_id: str
    state_names: list[str]
    dt: float | None
    P: np.ndarray | None = None
    q: np.ndarray | None = None
    lower: dict = field(default_factory=dict)        # state -> lower bound (finite only)
    upper: dict = field(default_factory=dict)        # state -> upper bound
    lower_row: dict = field(default_factory=dict)    # state -> (row index of P, |P_ij|)
    upper_row: dict = field(default_factory=dict)
    targets: dict = field(default_factory=dict)      # scenario -> target vector (or None)
    initial: dict = field(default_factory=dict)      # scenario -> configured initial state
    notes: list = field(default_factory=list)
    source: str = "tables"
    units: dict = field(default_factory=dict)        # state -> declared unit (empty: none declared)
    boxes: dict = field(default_factory=dict)        # scenario -> (P, q)
    uncertainty: dict = field(default_factory=dict)  # scenario -> declared uncertainty (non-empty only)
    other_rows: int = 0                              # rows of P that are not box rows

    def set_box(self, P, q) -> None:
        """Take ``P x <= q`` as the constraints (and their box rows as the bounds)."""
        self.P, self.q = np.asarray(P, dtype=float), np.asarray(q, dtype=float)
        bounds = box_bounds(self.P, self.q, self.state_names)
        self.lower, self.upper, self.lower_row, self.upper_row, self.other_rows = bounds

    def for_scenario(self, name: str) -> "TaskInfo":
        """This task with the constraints of scenario ``name`` (itself when they are the same or unknown)."""
        box = self.boxes.get(name)
        if box is None or self.P is None or (np.array_equal(box[0], self.P) and np.array_equal(box[1], self.q)):
            return self
        out = replace(self)
        out.set_box(*box)
        return out

    @property
    def is_quadrotor(self) -> bool:
        return "quadrotor" in self.env_id.lower()

    @property
    def time_label(self) -> str:
        return "time [s]" if self.dt else "step t [-]"

    def times(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return t * self.dt if self.dt else t

    def constrained(self) -> list[str]:
        return [s for s in self.state_names if s in self.lower or s in self.upper]


def box_bounds(P, q, state_names) -> tuple[dict, dict, dict, dict, int]:
    """Per-state bounds from the rows of ``P x <= q`` that are (scaled) ±unit vectors.

    Returns ``lower, upper`` (state -> bound; the tightest row wins),
    ``lower_row, upper_row`` (state -> ``(row, |P_ij|)`` of that row) and the
    number of rows that are not box rows.
    """
    P = np.asarray(P, dtype=float)
    q = np.asarray(q, dtype=float)
    lower, upper, lower_row, upper_row = {}, {}, {}, {}
    other = 0
    for i, row in enumerate(P):
        nz = np.flatnonzero(row != 0)
        if len(nz) != 1:
            other += 1
            continue
        j = int(nz[0])
        name = state_names[j]
        coef = row[j]
        bound = q[i] / coef
        if coef > 0 and (name not in upper or bound < upper[name]):
            upper[name], upper_row[name] = float(bound), (i, float(abs(coef)))
        elif coef < 0 and (name not in lower or bound > lower[name]):
            lower[name], lower_row[name] = float(bound), (i, float(abs(coef)))
    return lower, upper, lower_row, upper_row, other


def _state_names_from_tables(res: Results) -> list[str]:
    """State names without the task: the plan's columns, else those of steps.csv between ``t`` and ``violation``
    (states, then inputs), cut to the length of a state vector of config.yaml's scenarios when one is given."""
    if res.plans is not None and len(res.plans.columns) and "k" in res.plans.columns:
        cols = list(res.plans.columns)
        return [c for c in cols[cols.index("k") + 1:] if not c.startswith(("backoff_", "true_"))]
    cols = list(res.steps.columns)
    if "t" not in cols or "violation" not in cols:
        return []
    names = [c for c in cols[cols.index("t") + 1:cols.index("violation")] if not c.startswith("obs_")]
    sizes = {len(v) for sc in res.config.get("scenarios") or [] for v in (sc.get("initial_state"), sc.get("target"))
             if isinstance(v, list)}
    return names[:sizes.pop()] if len(sizes) == 1 else names


def _info_from_record(res: Results, record: dict) -> TaskInfo:
    """The report's view of a ``task.json`` record (:func:`rkmpc_bench.taskfile.tasks_by_scenario`)."""
    from .taskfile import tasks_by_scenario

    env_id, entries, notes = tasks_by_scenario(record)
    info = TaskInfo(env_id, [], None, notes=list(notes))
    for sc in res.config.get("scenarios") or []:
        init = sc.get("initial_state")
        info.initial[sc.get("name")] = np.asarray(init, float) if isinstance(init, list) else None
    if not entries:
        raise ValueError("task.json lists no scenario")
    first = next(iter(entries.values()))
    info.state_names, info.dt = list(first["state_names"]), float(first["dt"])
    n = len(info.state_names)
    for name, e in entries.items():
        info.targets[name] = np.asarray(e["target"], dtype=float)
        info.boxes[name] = (np.asarray(e["P"], dtype=float).reshape(-1, n), np.asarray(e["q"], dtype=float))
        if e.get("uncertainty"):
            info.uncertainty[name] = e["uncertainty"]
    odd = [name for name, e in entries.items() if list(e["state_names"]) != info.state_names or e["dt"] != first["dt"]]
    if odd:
        info.notes.append(f"Scenario(s) {', '.join(f'`{o}`' for o in odd)} declare other state names or another "
                          "sampling time than the first; the figures use the first's.")
    if first.get("state_units") is not None:
        info.units = dict(zip(info.state_names, first["state_units"]))
    info.set_box(*next(iter(info.boxes.values())))
    if info.other_rows:
        info.notes.append(f"{info.other_rows} constraint row(s) of P are not box rows (not ±unit vectors); "
                          "they are not drawn in the figures.")
    return info


def task_info(res: Results) -> TaskInfo:
    """The folder's task: from ``task.json``; without one, rebuilt from ``config.yaml``; else from the tables.

    Each fallback adds a note saying where the task came from and what the
    report lacks.
    """
    from .taskfile import TASK_FILE, read_task_file, record_from_config

    info = None
    try:
        record = read_task_file(res.path)
        why = "" if record is not None else f"This folder has no `{TASK_FILE}` (it predates it)"
        info = None if record is None else _info_from_record(res, record)
    except ValueError as exc:   # named relative to the folder: the report holds no absolute path
        why = f"`{TASK_FILE}` is unreadable ({str(exc).replace(str(res.path / TASK_FILE), TASK_FILE)})"
    if info is not None:
        info.source = "task.json"
        if record.get("written_by") == "rkmpc-bench task":
            info.notes.insert(0, f"`{TASK_FILE}` was added after the run (`rkmpc-bench task`), rebuilt from "
                                 "config.yaml with the env code installed then, not recorded by the run itself.")
        if not info.units:
            info.notes.append(f"The task declares no units (`{TASK_FILE}`: state_units null): axes show the "
                              "state names only.")
        return info
    env_cfg = res.config.get("env") or {}
    env_id = str((env_cfg.get("id") if isinstance(env_cfg, dict) else env_cfg)
                 or (res.steps["env"].iloc[0] if "env" in res.steps and len(res.steps) else "?"))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            info = _info_from_record(res, record_from_config(res.config, "report"))
    except Exception as exc:  # no bounds, but the report is still written
        info = TaskInfo(env_id, _state_names_from_tables(res), None)
        for sc in res.config.get("scenarios") or []:
            target = sc.get("target")
            fits = isinstance(target, list) and len(target) == len(info.state_names)
            info.targets[sc.get("name")] = np.asarray(target, float) if fits else None
            init = sc.get("initial_state")
            info.initial[sc.get("name")] = np.asarray(init, float) if isinstance(init, list) else None
        info.notes.append(
            f"{why}, and the env `{env_id}` could not be instantiated to rebuild the task from config.yaml "
            f"({type(exc).__name__}: {exc}). So this report lacks the constraint bounds (not drawn or listed), "
            "the sampling time (time axes in steps), the declared uncertainty, and every target that config.yaml "
            "does not give (not drawn); state names are taken from the tables and units are guessed from the env "
            f"id. `rkmpc-bench task FOLDER` adds `{TASK_FILE}` where the env can be made.")
        return info
    info.source = "config.yaml"
    guessed = "" if info.units else "; units are guessed from the env id"
    info.notes.insert(0, f"{why}: the task was rebuilt from config.yaml by making the env `{env_id}` with the code "
                         f"installed now{guessed}. `rkmpc-bench task FOLDER` writes `{TASK_FILE}`.")
    return info
