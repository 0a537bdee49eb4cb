"""Experiment configs: YAML in, validated dataclasses out.

Every error raised here is a :class:`ConfigError` (a ``ValueError``) whose
message starts with the dotted path of the offending field and quotes its
value, e.g. ``controllers[1].params.horizon: expected a positive integer, got -3``.
Validation happens before any work starts: :func:`validate_experiment` also
builds the env, resets it at every scenario and instantiates every controller.

Schema (all keys optional except ``env``, ``scenarios`` and ``controllers``)::

    name: duffing_paper            # results go to results/<name>/ unless `output` is given
    env: {id: rkmpc_bench/Duffing-v0, kwargs: {}}
    episode_steps: 80              # closed-loop steps per episode
    reach_tol: 0.05                # reached_target <=> final ||x_T - target|| < reach_tol
    violation_tol: 1.0e-6          # a step violates when max(P x - q) > violation_tol
    margin_tol: 0.05               # a step is "near a bound" within this distance (near_bound_time_s)
    deadline_fraction: 0.1         # deadline_miss_rate_frac counts cycles (update + act) over this share of dt
    plan_steps: [0, 10]            # steps whose planned trajectory and back-offs go to plans.csv
    seeds: [0, 1, 2]               # training-data seeds (or {range: [0, 20]})
    data: {trajectories: 5, steps: 6, action_scale: 1.0}   # policy: random | {controller: pid-hover, noise: 0.3}
    controller_defaults: {horizon: 10, Q: 1.0, R: 0.01}   # merged under every controller's params
    scenarios:
      - {name: case1, initial_state: [0.5, 0.0], target: [-1.25, 0.0]}
      - {name: weak, initial_state: [-0.5, -2.0], target: [0.0, 0.0], env_kwargs: {max_force: 2.0}}
      - random: {count: 10, seed: 7, initial_lower: [-1.5, -1.0], initial_upper: [0.5, 0.5],
                 target_lower: [-1.5, 0.0], target_upper: [0.5, 0.0]}
    controllers:
      - {name: nominal-kmpc}
      - {name: rkmpc-paper, label: rkmpc-paper-L10, params: {lipschitz_factor: 10}}
      - {name: "mypkg.mymodule:MyController", params: {...}}
    output: results/duffing_paper

The ``config.yaml`` a run writes into its results folder (the resolved
config: random scenarios drawn, seeds listed, the cost explicit) reads back
as a config, so ``rkmpc-bench run results/NAME/config.yaml -o OTHER``
runs the same experiment again. It holds two keys of its own: ``run`` (what
the run that wrote it did: kind, episodes, whether cut short), which is read
and ignored, and each controller's ``defaults`` (the ``controller_defaults``
it was given), which a config may also use, over ``controller_defaults``.
"""
from __future__ import annotations

import copy
import importlib.resources
from dataclasses import asdict, dataclass, field
from typing import Any
from pathlib import Path

import numpy as np
import yaml

__all__ = [
    "make_env",
    "ConfigError",
    "ConfigWarning",
    "MAX_SEEDS",
    "MAX_CONFIG_BYTES",
    "config_path",
    "read_config_file",
    "EnvSpec",
    "DataSpec",
    "Scenario",
    "ControllerSpec",
    "Experiment",
    "load_config",
    "parse_experiment",
    "shipped_configs",
    "validate_experiment",
]


class ConfigError(ValueError):
    """A config field has a bad value; the message names the field and the value."""


class ConfigWarning(UserWarning):
    """A setting that runs but whose results need a caveat (a target outside the constraints, a lifting
    the data cannot determine). The runner records these in the ``warnings`` column of ``episodes.csv``."""


#: The most seeds a config (or ``--seeds``) may ask for.
MAX_SEEDS = 100_000
#: The largest config file read, in bytes (a config is a page of YAML; this refuses a stray data file).
MAX_CONFIG_BYTES = 1 << 20


def _check_keys(d, allowed, where):
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a mapping, got {d!r}")
    for key in d:
        if key not in allowed:
            raise ConfigError(f"{where}.{key}: unknown key (value {d[key]!r}); allowed keys: {sorted(allowed)}")


def _pos_int(value, where, minimum=1):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"{where}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def _pos_float(value, where, allow_zero=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        raise ConfigError(f"{where}: expected a {'nonnegative' if allow_zero else 'positive'} finite number, got {value!r}")
    return float(value)


def _fraction(value, where):
    """A number in ``(0, 1]``."""
    value = _pos_float(value, where)
    if value > 1:
        raise ConfigError(f"{where}: expected a number in (0, 1], got {value!r}")
    return value


def _vector(value, where):
    if value is None:
        return None
    if isinstance(value, str):
        if value == "random":
            return value
        raise ConfigError(f"{where}: expected a list of numbers or 'random', got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a list of numbers, got {value!r}") from None
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: expected a flat list of finite numbers, got {value!r}")
    return [float(v) for v in arr]


@dataclass(frozen=True)
class EnvSpec:
    """Which registered gymnasium env, with which constructor arguments."""

    id: str
    kwargs: dict = field(default_factory=dict)


@dataclass(frozen=True)
class DataSpec:
    """How training data is collected (Sec. IV-A: 5 trajectories x 6 steps of random control).

    ``action_scale`` shrinks the uniform random inputs about the centre of the
    action box; every trajectory starts at the scenario's initial state.
    ``policy`` is ``"random"`` (the paper's i.i.d. inputs) or a mapping
    ``{controller: NAME, params: {...}, noise: SIZE}``: a baseline controller's
    action plus i.i.d. uniform noise of that size
    (:class:`rkmpc_bench.data.ControllerExploration`).
    """

    trajectories: int = 5
    steps: int = 6
    action_scale: float = 1.0
    policy: str | dict = "random"

    def make_policy(self, env):
        """The data-collection policy for ``env`` (None: the default uniform one)."""
        if self.policy == "random":
            return None
        from rkmpc_bench.controllers.registry import make_controller
        from rkmpc_bench.data import ControllerExploration

        ctrl = make_controller(self.policy["controller"], self.policy.get("params") or {})
        return ControllerExploration(ctrl, float(self.policy.get("noise", 0.0)),
                                     env.action_space.low, env.action_space.high)


@dataclass(frozen=True)
class Scenario:
    """An evaluation case: initial state and target (``None``: the env's default).

    ``env_kwargs`` override the experiment's env arguments for this scenario
    (e.g. tighter bounds, a weaker actuator, a disturbance).
    """

    name: str
    initial_state: list | str | None = None
    target: list | None = None
    env_kwargs: dict = field(default_factory=dict)

    def reset_options(self) -> dict:
        opts = {}
        if self.initial_state is not None:
            opts["initial_state"] = self.initial_state
        if self.target is not None:
            opts["target"] = self.target
        return opts


@dataclass(frozen=True)
class ControllerSpec:
    """A controller by registry name or ``module:Class``, its table label and parameters.

    ``defaults`` are the config's ``controller_defaults``: passed to the
    controller only where its constructor accepts them, while every key of
    ``params`` must be accepted.
    """

    name: str
    label: str
    params: dict = field(default_factory=dict)
    defaults: dict = field(default_factory=dict)

    def make(self):
        """A fresh controller instance."""
        from rkmpc_bench.controllers.registry import make_controller

        return make_controller(self.name, self.params, self.defaults)


@dataclass(frozen=True)
class CostSpec:
    """The benchmark's tracking cost ``J``, the same for every controller and for the certificates.

    ``J = sum_{t=0}^{T-1} (x_{t+1} - target)' Q (x_{t+1} - target) + u_t' R u_t`` over
    the episode, on the true state and the applied (clipped) action
    (:func:`rkmpc_bench.metrics.tracking_cost`). ``Q`` and ``R`` are a scalar,
    a diagonal or a full matrix; by default they are the config's
    ``controller_defaults`` ``Q`` and ``R`` (else 1 and 0.01, the MPCs'
    own defaults), so the benchmark scores the cost the MPCs minimise.
    """

    Q: Any = 1.0
    R: Any = 0.01

    def matrices(self, task) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, R)`` as ``n x n`` and ``m x m`` arrays for ``task`` (``ValueError`` naming ``cost.Q`` / ``cost.R``)."""
        from rkmpc_bench.controllers.mpc import weight_matrix

        return weight_matrix(self.Q, task.n, "cost.Q"), weight_matrix(self.R, task.m, "cost.R")


@dataclass(frozen=True)
class Experiment:
    """A whole experiment, resolved (defaults filled in)."""

    name: str
    env: EnvSpec
    scenarios: tuple[Scenario, ...]
    controllers: tuple[ControllerSpec, ...]
    data: DataSpec = DataSpec()
    episode_steps: int = 80
    seeds: tuple[int, ...] = (0,)
    reach_tol: float = 0.05
    violation_tol: float = 1e-6
    margin_tol: float = 0.05
    plan_steps: tuple[int, ...] = (0, 10)
    output: str | None = None
    cost: CostSpec = CostSpec()
    tube_check_every: int = 1
    deadline_fraction: float = 0.1
    description: str = ""

    def to_dict(self) -> dict:
        """The resolved config as plain data (what ``config.yaml`` of a results folder holds)."""
        d = asdict(self)
        d["scenarios"] = [asdict(s) for s in self.scenarios]
        d["controllers"] = [asdict(c) for c in self.controllers]
        d["seeds"] = list(self.seeds)
        d["plan_steps"] = list(self.plan_steps)
        return d

    def output_dir(self) -> Path:
        return Path(self.output) if self.output else Path("results") / self.name


_TOP_KEYS = {"name", "env", "episode_steps", "reach_tol", "violation_tol", "seeds", "data",
             "controller_defaults", "scenarios", "controllers", "output", "description", "plan_steps", "margin_tol",
             "cost", "tube_check_every", "deadline_fraction", "run"}


def _parse_seeds(value):
    if value is None:
        return (0,)
    if isinstance(value, dict):
        _check_keys(value, {"range"}, "seeds")
        r = value.get("range")
        if not (isinstance(r, list) and len(r) == 2):
            raise ConfigError(f"seeds.range: expected [start, stop], got {r!r}")
        start, stop = (_pos_int(v, "seeds.range", minimum=0) for v in r)
        if stop <= start:
            raise ConfigError(f"seeds.range: stop must exceed start, got {r!r}")
        if stop - start > MAX_SEEDS:
            raise ConfigError(f"seeds.range: {r!r} gives {stop - start} seeds; at most {MAX_SEEDS} are allowed")
        return tuple(range(start, stop))
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ConfigError(f"seeds: expected a non-empty list of integers, got {value!r}")
    if len(value) > MAX_SEEDS:
        raise ConfigError(f"seeds: {len(value)} seeds listed; at most {MAX_SEEDS} are allowed")
    seeds = tuple(_pos_int(v, f"seeds[{i}]", minimum=0) for i, v in enumerate(value))
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: duplicate seeds in {value!r}")
    return seeds


def _random_scenarios(block: dict, where: str) -> list:
    """Seeded random (initial state, target) pairs: ``{random: {count, seed, initial_lower, ...}}``.

    Initial states are uniform in the box ``[initial_lower, initial_upper]``
    and targets uniform in ``[target_lower, target_upper]`` (set a component's
    lower and upper bound equal to fix it, e.g. a zero target velocity). Keep
    both boxes inside the safe set; the env rejects an initial state outside
    its constraints before any work. The pairs are drawn here, so the resolved
    config (``config.yaml`` of a run) lists them explicitly.
    """
    _check_keys(block, {"random"}, where)
    spec = block["random"]
    where = f"{where}.random"
    _check_keys(spec, {"count", "seed", "initial_lower", "initial_upper", "target_lower", "target_upper",
                       "env_kwargs", "prefix"}, where)
    count = _pos_int(spec.get("count"), f"{where}.count")
    seed = _pos_int(spec.get("seed", 0), f"{where}.seed", minimum=0)
    boxes = {}
    for key in ("initial_lower", "initial_upper", "target_lower", "target_upper"):
        if key not in spec:
            raise ConfigError(f"{where}.{key}: missing (a list with one bound per state)")
        boxes[key] = np.asarray(_vector(spec[key], f"{where}.{key}"))
    for kind in ("initial", "target"):
        lo, hi = boxes[f"{kind}_lower"], boxes[f"{kind}_upper"]
        if lo.shape != hi.shape or np.any(lo > hi):
            raise ConfigError(f"{where}.{kind}_lower/upper: expected lower <= upper of one length, got {lo.tolist()} and {hi.tolist()}")
    if boxes["initial_lower"].shape != boxes["target_lower"].shape:
        raise ConfigError(f"{where}: initial and target boxes must have one length")
    env_kwargs = spec.get("env_kwargs") or {}
    prefix = spec.get("prefix", "random")
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        x0 = rng.uniform(boxes["initial_lower"], boxes["initial_upper"])
        tgt = rng.uniform(boxes["target_lower"], boxes["target_upper"])
        out.append(Scenario(f"{prefix}{k:03d}", [float(v) for v in x0], [float(v) for v in tgt], dict(env_kwargs)))
    return out


def _parse_plan_steps(value):
    if not isinstance(value, list):
        raise ConfigError(f"plan_steps: expected a list of step indices, got {value!r}")
    return tuple(_pos_int(v, f"plan_steps[{i}]", minimum=0) for i, v in enumerate(value))


def parse_experiment(raw: dict, default_name: str = "experiment") -> Experiment:
    """Validate the structure of a config mapping and resolve its defaults."""
    if isinstance(raw, dict) and "sweep" in raw:
        raise ConfigError("sweep: this is a sweep config; run it with `rkmpc-bench sweep`")
    _check_keys(raw, _TOP_KEYS, "config")
    if raw.get("run") is not None and not isinstance(raw["run"], dict):   # a results folder's record: ignored
        raise ConfigError(f"run: expected the mapping a results folder's config.yaml holds, got {raw['run']!r}")
    name = raw.get("name", default_name)
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"name: expected a non-empty string without '/', got {name!r}")

    env_raw = raw.get("env")
    if isinstance(env_raw, str):
        env_raw = {"id": env_raw}
    if env_raw is None:
        raise ConfigError("env: missing (e.g. env: {id: rkmpc_bench/Duffing-v0})")
    _check_keys(env_raw, {"id", "kwargs"}, "env")
    if not isinstance(env_raw.get("id"), str):
        raise ConfigError(f"env.id: expected a registered gymnasium id, got {env_raw.get('id')!r}")
    kwargs = env_raw.get("kwargs") or {}
    if not isinstance(kwargs, dict):
        raise ConfigError(f"env.kwargs: expected a mapping, got {kwargs!r}")
    env = EnvSpec(env_raw["id"], dict(kwargs))

    data_raw = raw.get("data") or {}
    _check_keys(data_raw, {"trajectories", "steps", "action_scale", "policy"}, "data")
    policy = data_raw.get("policy", "random")
    if policy != "random":
        _check_keys(policy, {"controller", "params", "noise"}, "data.policy")
        if not isinstance(policy.get("controller"), str):
            raise ConfigError(f"data.policy.controller: expected a controller name, got {policy.get('controller')!r}")
        _pos_float(policy.get("noise", 0.0), "data.policy.noise", allow_zero=True)
        policy = dict(policy)
    data = DataSpec(
        trajectories=_pos_int(data_raw.get("trajectories", 5), "data.trajectories"),
        steps=_pos_int(data_raw.get("steps", 6), "data.steps"),
        action_scale=_pos_float(data_raw.get("action_scale", 1.0), "data.action_scale"),
        policy=policy,
    )
    if data.action_scale > 1:
        raise ConfigError(f"data.action_scale: must be in (0, 1], got {data.action_scale!r}")

    sc_raw = raw.get("scenarios")
    if not isinstance(sc_raw, list) or not sc_raw:
        raise ConfigError(f"scenarios: expected a non-empty list, got {sc_raw!r}")
    scenarios = []
    for i, s in enumerate(sc_raw):
        where = f"scenarios[{i}]"
        if isinstance(s, dict) and "random" in s:
            scenarios.extend(_random_scenarios(s, where))
            continue
        _check_keys(s, {"name", "initial_state", "target", "env_kwargs"}, where)
        sname = s.get("name", f"scenario{i}")
        if not isinstance(sname, str) or not sname:
            raise ConfigError(f"{where}.name: expected a non-empty string, got {sname!r}")
        target = _vector(s.get("target"), f"{where}.target")
        if target == "random":
            raise ConfigError(f"{where}.target: expected a list of numbers, got 'random'")
        env_kwargs = s.get("env_kwargs") or {}
        if not isinstance(env_kwargs, dict):
            raise ConfigError(f"{where}.env_kwargs: expected a mapping, got {env_kwargs!r}")
        scenarios.append(Scenario(sname, _vector(s.get("initial_state"), f"{where}.initial_state"), target,
                                  dict(env_kwargs)))
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ConfigError(f"scenarios: duplicate scenario names {names}")

    defaults = raw.get("controller_defaults") or {}
    if not isinstance(defaults, dict):
        raise ConfigError(f"controller_defaults: expected a mapping, got {defaults!r}")
    ctrl_raw = raw.get("controllers")
    if not isinstance(ctrl_raw, list) or not ctrl_raw:
        raise ConfigError(f"controllers: expected a non-empty list, got {ctrl_raw!r}")
    controllers = []
    for i, c in enumerate(ctrl_raw):
        where = f"controllers[{i}]"
        if isinstance(c, str):
            c = {"name": c}
        _check_keys(c, {"name", "label", "params", "defaults"}, where)
        cname = c.get("name")
        if not isinstance(cname, str) or not cname:
            raise ConfigError(f"{where}.name: expected a controller name, got {cname!r}")
        params = c.get("params") or {}
        if not isinstance(params, dict):
            raise ConfigError(f"{where}.params: expected a mapping, got {params!r}")
        label = c.get("label", cname)
        if not isinstance(label, str) or not label:
            raise ConfigError(f"{where}.label: expected a non-empty string, got {label!r}")
        own = c.get("defaults") or {}    # a resolved config's (config.yaml of a results folder)
        if not isinstance(own, dict):
            raise ConfigError(f"{where}.defaults: expected a mapping, got {own!r}")
        controllers.append(ControllerSpec(cname, label, dict(params), copy.deepcopy({**defaults, **own})))
    labels = [c.label for c in controllers]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"controllers: duplicate labels {labels}; give each a distinct `label`")

    output = raw.get("output")
    if output is not None and not isinstance(output, str):
        raise ConfigError(f"output: expected a path string, got {output!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"description: expected a string, got {description!r}")
    cost_raw = raw.get("cost") or {}
    _check_keys(cost_raw, {"Q", "R"}, "cost")
    cost = CostSpec(Q=copy.deepcopy(cost_raw.get("Q", defaults.get("Q", 1.0))),
                    R=copy.deepcopy(cost_raw.get("R", defaults.get("R", 0.01))))
    return Experiment(
        name=name,
        env=env,
        scenarios=tuple(scenarios),
        controllers=tuple(controllers),
        data=data,
        episode_steps=_pos_int(raw.get("episode_steps", 80), "episode_steps"),
        seeds=_parse_seeds(raw.get("seeds")),
        reach_tol=_pos_float(raw.get("reach_tol", 0.05), "reach_tol"),
        violation_tol=_pos_float(raw.get("violation_tol", 1e-6), "violation_tol", allow_zero=True),
        margin_tol=_pos_float(raw.get("margin_tol", 0.05), "margin_tol", allow_zero=True),
        plan_steps=_parse_plan_steps(raw.get("plan_steps", [0, 10])),
        output=output,
        cost=cost,
        tube_check_every=_pos_int(raw.get("tube_check_every", 1), "tube_check_every", minimum=0),
        deadline_fraction=_fraction(raw.get("deadline_fraction", 0.1), "deadline_fraction"),
        description=description,
    )


def shipped_configs() -> dict[str, Path]:
    """Configs shipped with the package, by name (file stem)."""
    root = importlib.resources.files("rkmpc_bench.configs")
    return {Path(p.name).stem: Path(str(p)) for p in root.iterdir() if p.name.endswith(".yaml")}


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key that appears twice in one mapping (PyYAML keeps the last)."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue    # `<<: *base` merges may be overridden by the keys beside them
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:
                    continue    # an unhashable key: the base constructor reports it
                if first is not None:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first on line {first}); a key may appear once "
                        "in a mapping", key_node.start_mark)
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


def _yaml_error(path: Path, exc: yaml.YAMLError) -> ConfigError:
    """One line: the file, the line and column, and what is wrong."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    where = f" line {mark.line + 1}, column {mark.column + 1}:" if mark is not None else ""
    return ConfigError(f"config: {path} is not valid YAML:{where} {' '.join(str(problem).split())}")


def config_path(source) -> Path:
    """The file of a config given as a path or as a shipped config name."""
    path = Path(source)
    if path.exists():
        return path
    shipped = shipped_configs()
    if str(source) in shipped:
        return shipped[str(source)]
    raise ConfigError(f"config: no file {str(source)!r} and no shipped config of that name; shipped: {sorted(shipped)}")


def read_config_file(path) -> dict:
    """The raw mapping of a YAML config file, or a one-line :class:`ConfigError` naming the file.

    Refused: a folder, a file over :data:`MAX_CONFIG_BYTES`, a binary file (a
    NUL byte), text that is not UTF-8 (e.g. Latin-1), invalid YAML and a key
    repeated in a mapping. An empty file is an empty mapping.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"config: {path} is a folder, not a YAML file")
    try:
        size = path.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(f"config: {path} is {size} bytes; a config file may have at most "
                              f"{MAX_CONFIG_BYTES} bytes (1 MB)")
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"config: cannot read {path}: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise ConfigError(f"config: {path} is a binary file (a NUL byte at offset {data.index(bytes(1))}), "
                          "not YAML text")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config: {path} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                          "save it as UTF-8") from None
    try:
        raw = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as exc:
        raise _yaml_error(path, exc) from None
    return {} if raw is None else raw


def load_config(source) -> Experiment:
    """Load an experiment from a YAML path, a shipped config name, or a mapping."""
    if isinstance(source, dict):
        return parse_experiment(source)
    path = config_path(source)
    return parse_experiment(read_config_file(path), default_name=path.stem)


def make_env(exp: Experiment, sc: Scenario | None = None):
    """The env of experiment ``exp`` for scenario ``sc`` (its ``env_kwargs`` over the experiment's), as the runner makes it.

    ``max_episode_steps`` covers the longer of an episode and a data trajectory
    (plus one), and gymnasium's env checker is off (the suite's envs pass it in
    the tests; a user's env is checked once by :func:`validate_experiment`).
    """
    import gymnasium as gym

    kwargs = {**exp.env.kwargs, **(sc.env_kwargs if sc is not None else {})}
    return gym.make(exp.env.id, max_episode_steps=max(exp.episode_steps, exp.data.steps) + 1,
                    disable_env_checker=True, **kwargs)


def validate_experiment(exp: Experiment) -> None:
    """Check everything that can be checked before any work: env, scenarios, controllers.

    Builds the env (unknown id or bad kwargs fail here), resets it at every
    scenario (a bad or unsafe initial state fails here), and instantiates every
    controller (unknown names or parameters fail here).
    """
    import gymnasium as gym

    import rkmpc_bench  # noqa: F401  (registers the envs)

    # gymnasium's "module:EnvId" form: import the module (which registers the env), then look the id up
    module, env_name = (None, exp.env.id) if ":" not in exp.env.id else exp.env.id.split(":", 1)
    if module is not None:
        try:
            importlib.import_module(module)
        except Exception as exc:
            raise ConfigError(f"env.id: cannot import module {module!r} of {exp.env.id!r}: "
                              f"{type(exc).__name__}: {exc}") from exc
    if env_name not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("rkmpc_bench/"))
        where = f"module {module!r} registers no env {env_name!r}" if module else f"unknown env {env_name!r}"
        raise ConfigError(f"env.id: {where}; registered by this suite: {known} (a module of yours: 'module:EnvId')")
    try:
        env = gym.make(exp.env.id, **exp.env.kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"env.kwargs: {exp.env.kwargs!r} rejected by {exp.env.id}: {exc}") from exc
    try:
        try:
            task = env.get_wrapper_attr("task")
        except AttributeError:
            task = None
        if task is None:
            raise ConfigError(f"env.id: {exp.env.id!r} declares no task; wrap it to attach one "
                              "(rkmpc_bench.wrappers.TaskWrapper)")
        for i, sc in enumerate(exp.scenarios):
            try:
                sc_env = gym.make(exp.env.id, **{**exp.env.kwargs, **sc.env_kwargs}) if sc.env_kwargs else env
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"scenarios[{i}] ({sc.name}).env_kwargs: {sc.env_kwargs!r} rejected: {exc}") from exc
            try:
                sc_env.reset(seed=0, options=sc.reset_options())
            except ValueError as exc:
                raise ConfigError(f"scenarios[{i}] ({sc.name}): {exc}") from exc
            finally:
                if sc_env is not env:
                    sc_env.close()
        task = env.get_wrapper_attr("task")
    finally:
        env.close()
    if exp.data.policy != "random":
        try:
            from rkmpc_bench.controllers.registry import make_controller

            make_controller(exp.data.policy["controller"], exp.data.policy.get("params") or {}).validate(task)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"data.policy: {exc}") from exc
    _check_defaults_reach_a_controller(exp)
    for i, c in enumerate(exp.controllers):
        try:
            c.make().validate(task)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"controllers[{i}] ({c.label}): {exc}") from exc
    try:   # after the controllers: a bad controller_defaults Q or R is named there first
        exp.cost.matrices(task)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def _check_defaults_reach_a_controller(exp: Experiment) -> None:
    """A ``controller_defaults`` key that no listed controller accepts is a misspelling: refuse it.

    ``Q`` and ``R`` are always accepted: they also set the benchmark's tracking
    cost (:class:`CostSpec`) when the config has no ``cost``.

    (``controller_defaults`` reach each controller only where its constructor
    accepts them, so without this check ``horizn: 5`` would run silently with
    the default horizon.)
    """
    from rkmpc_bench.controllers.registry import accepted_parameters, resolve_controller

    defaults = {k: None for c in exp.controllers for k in c.defaults}   # a controller's own defaults included
    accepted: set[str] = {"Q", "R"}   # they also define the benchmark's tracking cost (CostSpec)
    for c in exp.controllers:
        try:
            accepted.update(accepted_parameters(resolve_controller(c.name), legacy=True))
        except ValueError:
            return  # an unknown controller is reported by the controller check that follows
    unknown = sorted(k for k in defaults if k not in accepted)
    if unknown:
        raise ConfigError(f"controller_defaults: no controller uses the default {unknown[0]!r} (none of "
                          f"{', '.join(c.label for c in exp.controllers)} accepts it; accepted: {sorted(accepted)})")
