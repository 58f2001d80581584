"""A training run's config: the run-level `TrainConfig`, and the plain composed config (what
train.py's Hydra config becomes, or a dict written by hand) turned into typed configs.

The composed config has three parts: the run-level keys (TrainConfig's fields but the env
ones), `env` ({name, overrides, randomize}) and `agent` ({name, **the agent's config});
`distributed` is read by `start_runtime`, before JAX starts. Nothing here imports Hydra.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
from typing import Any

import jax

import rlcart
from agents.base import AgentSpec, get_agent
from agents.hparams import data_fields, from_dict, hp, key_table, require
from rlcart.folders import user_cache_dir
from rlcart.vec import device_count

# TrainConfig fields from the env group
ENV_FIELDS = ("env", "env_overrides", "train_overrides", "randomize")
_NOT_TRAIN_KEYS = ("agent", "env", "sweep", "run_dir", "distributed", "hydra")
_DISTRIBUTED_KEYS = ("enabled", "coordinator_address", "num_processes", "process_id")
# Fields that change what the host does between programs, never a program.
LOOP_FIELDS = (
    "resume",
    "overwrite",
    "progress",
    "stop_when_solved",
    "stop_success",
    "checkpoint_every",
    "eval_every",
    "video_every",
    "stall_warning_s",
    "cache_dir",
)


def default_cache_dir() -> str:
    """$XDG_CACHE_HOME/rlcart/jax, or ~/.cache/rlcart/jax when XDG_CACHE_HOME is unset."""
    return user_cache_dir("jax")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Run-level settings: the top-level keys of train.py's config, and the env group."""

    env: str = "balance"  # registered task name (env.name)
    env_overrides: tuple[tuple[str, Any], ...] = ()  # the system's parameter overrides
    # parameter overrides of the training envs only, on top of env_overrides (e.g. shorter
    # episodes, so more starts are seen); evaluation and the solved bar keep the task's.
    train_overrides: tuple[tuple[str, Any], ...] = ()
    randomize: tuple[tuple[str, tuple[float, float]], ...] = ()  # per-env U(low, high) physics
    num_envs: int = hp(4096, ge=1, le=2**24)  # training envs per seed
    seed: int = 0  # seed k of num_seeds uses seed + k
    num_seeds: int = hp(1, ge=1)  # independent seeds trained together with jax.vmap
    # env steps per seed (rounded up to whole updates); at most 1e15, a step count that
    # TensorBoard's int64 steps and the progress bar hold
    total_steps: int = hp(10_000_000, ge=1, le=10**15)
    log_every: int = hp(10, ge=1)  # updates per jitted chunk (and per log write)
    eval_every: int = hp(1, ge=1)  # chunks between evaluations (and one at the end)
    eval_envs: int = hp(1024, ge=1)  # episodes per evaluation
    checkpoint_every: int = hp(10, ge=0)  # chunks between checkpoints (and at the end); 0: end
    resume: bool = False  # continue from the run directory's last checkpoint
    overwrite: bool = False  # a fresh run may delete another run's outputs in its run_dir
    stop_when_solved: bool = False  # end at the first evaluation that meets the task's bar
    # With stop_when_solved: end at the first evaluation that meets the task's bar and whose
    # success (every seed's) is at least this; the solved record keeps the task's bar alone.
    # None: the task's bar alone
    stop_success: float | None = hp(None, ge=0, le=1)
    progress: bool = True  # show a progress bar
    # Train in float64 (JAX's x64 mode: the env, the policy and every optimiser state); a
    # process-wide mode, set by start_runtime before JAX makes an array
    x64: bool = False
    diagnose_horizons: tuple[int, ...] = hp((), ge=1)  # gradient diagnostics at these horizons
    video_every: int = hp(0, ge=0)  # evaluations between rollout videos (TensorBoard + videos/)
    devices: Any = None  # None: one device; "all": every device (all processes); or a count
    cache_dir: str | None = default_cache_dir()  # JAX's persistent compilation cache; None: off
    # Seconds one wait (a compile, a chunk, an evaluation, a checkpoint write) may last before
    # the run says on stderr and in run_dir/watchdog.log that it makes no progress; 0: never
    stall_warning_s: float = hp(600.0, ge=0)
    # Swept agent fields, (name, values) sorted by name: every combination of the values
    # trains in the same program as the seeds (sweep.agent.<name>=[...]; parse_sweep).
    sweep: tuple[tuple[str, tuple[float, ...]], ...] = ()

    def combinations(self) -> list[dict[str, float]]:
        """Every combination of the swept values ({name: value}), the last name varying
        fastest; [{}] without a sweep."""
        return combinations(self.sweep)


def combinations(sweep: tuple[tuple[str, tuple[float, ...]], ...]) -> list[dict[str, float]]:
    """TrainConfig.combinations of a `sweep` value."""
    names = [name for name, _ in sweep]
    products = itertools.product(*(values for _, values in sweep))
    return [dict(zip(names, combo, strict=True)) for combo in products]


def parse_config(cfg: dict[str, Any]) -> tuple[TrainConfig, AgentSpec, Any]:
    """Plain dict of the composed config -> (TrainConfig, agent spec, agent config).

    Raises ValueError naming the key, the value and what is accepted.
    """
    env = dict(cfg.get("env") or {})
    env_name = env.pop("name", None)
    require(
        env_name in rlcart.registered(),
        "env.name",
        env_name,
        f"one of {', '.join(rlcart.registered())}",
    )
    overrides = {k: v for k, v in (env.pop("overrides", None) or {}).items() if v is not None}
    # Every override checked now, on the host (the Trainer builds the parameters).
    _, params = rlcart.make(env_name, **overrides)
    train = {k: v for k, v in (env.pop("train_overrides", None) or {}).items() if v is not None}
    if train:
        try:
            rlcart.make(env_name, params, **train)
        except ValueError as err:
            raise ValueError(f"env.train_overrides: {err}") from None
    ranges = {k: v for k, v in (env.pop("randomize", None) or {}).items() if v is not None}
    for name, bounds in ranges.items():
        require(
            isinstance(bounds, list | tuple) and len(bounds) == 2,
            f"env.randomize.{name}",
            bounds,
            "a pair [low, high]",
        )
    if env:
        raise ValueError(
            f"unknown key env.{sorted(env)[0]}; valid keys are: name, overrides, "
            "train_overrides, randomize"
        )
    top = {k: v for k, v in cfg.items() if k not in _NOT_TRAIN_KEYS}
    top.update(
        env=env_name,
        env_overrides=tuple(sorted(overrides.items())),
        train_overrides=tuple(sorted(train.items())),
        randomize=tuple(sorted((k, tuple(v)) for k, v in ranges.items())),
    )
    agent = dict(cfg.get("agent") or {})
    spec = get_agent(agent.pop("name", None))
    agent_config = from_dict(spec.config_cls, agent, where="agent")
    top["sweep"] = parse_sweep(cfg.get("sweep"), spec, agent)
    train_config = from_dict(TrainConfig, top, where="config")
    return train_config, spec, agent_config


def parse_sweep(sweep, spec: AgentSpec, agent: dict) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """`sweep` ({agent: {field: [values] or null}}) -> TrainConfig.sweep. Only the agent's
    data fields (`agents.hparams.data_fields`: its float fields but those declared static)
    can be swept (a static field decides what the program is, which one program cannot
    vary), each with a non-empty list of distinct values that the field accepts; every
    combination is checked as a whole config (the agent's `validate`)."""
    sweep = dict(sweep or {})
    fields = dict(sweep.pop("agent", None) or {})
    if sweep:
        raise ValueError(f"unknown key sweep.{sorted(sweep)[0]}; valid keys are: agent")
    floats = data_fields(spec.config_cls)
    out = []
    for name, values in sorted(fields.items()):
        if values is None:  # the schema's placeholder of every agent's float fields
            continue
        key = f"sweep.agent.{name}"
        require(
            name in floats,
            key,
            values,
            f"a list of values of one of agent {spec.name!r}'s data fields ({', '.join(floats)})",
        )
        require(
            isinstance(values, list | tuple) and len(values) >= 1,
            key,
            values,
            "a non-empty list of numbers, e.g. [1e-3,3e-3,1e-2]",
        )
        checked = tuple(
            getattr(from_dict(spec.config_cls, {**agent, name: v}, where="sweep.agent"), name)
            for v in values
        )
        require(len(set(checked)) == len(checked), key, list(values), "distinct values")
        out.append((name, checked))
    for combination in combinations(tuple(out)):
        from_dict(spec.config_cls, {**agent, **combination}, where="sweep.agent")
    return tuple(out)


def use_precision(x64: bool) -> None:
    """JAX's x64 mode on (float64 arrays by default) or off, for the whole process. Arrays
    made before keep their dtype, so this comes before a run builds anything."""
    jax.config.update("jax_enable_x64", bool(x64))


def check_precision(config: TrainConfig) -> None:
    """ValueError unless JAX's x64 mode in this process is what `config.x64` asks for."""
    mode = bool(jax.config.jax_enable_x64)
    require(
        config.x64 == mode,
        "config.x64",
        config.x64,
        f"{str(mode).lower()}, the x64 mode of this process: start it with "
        f"agents.training.config.start_runtime(cfg) or use_precision({config.x64}) before JAX "
        "makes an array (train.py does)",
    )


def start_runtime(cfg: dict[str, Any]) -> None:
    """What must happen before JAX starts: JAX's x64 mode as `x64` asks (use_precision); on
    a CPU, one device per core when `devices` is
    set (rlcart.use_cpu_cores, without its fusion setting; only the CPU backend's count,
    so harmless on a GPU), and
    `jax.distributed.initialize` when `distributed.enabled` (the fields left null are
    found by JAX from the cluster's environment: Slurm, Open MPI, Kubernetes, ...)."""
    x64 = cfg.get("x64", False)
    require(isinstance(x64, bool), "config.x64", x64, "true or false")
    use_precision(x64)
    dist = dict(cfg.get("distributed") or {})
    unknown = sorted(set(dist) - set(_DISTRIBUTED_KEYS))
    if unknown:
        raise ValueError(
            f"unknown key distributed.{unknown[0]}; valid keys are: {', '.join(_DISTRIBUTED_KEYS)}"
        )
    enabled = dist.get("enabled", False)
    require(isinstance(enabled, bool), "distributed.enabled", enabled, "true or false")
    kwargs = {}
    for key in ("num_processes", "process_id"):
        value = dist.get(key)
        if value is not None:
            require(str(value).isdigit(), f"distributed.{key}", value, "an integer >= 0")
            kwargs[key] = int(value)
    if dist.get("coordinator_address") is not None:
        kwargs["coordinator_address"] = str(dist["coordinator_address"])
    forced = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
    if cfg.get("devices") is not None and not forced:
        # Without XLA's multi-output fusion: it speeds up a simulator-bound loop but slows
        # APG's training step (docs/throughput.md).
        rlcart.use_cpu_cores(multi_output_fusion=False)
    if enabled:
        try:
            jax.distributed.initialize(**kwargs)
        except ValueError as err:
            raise ValueError(
                f"distributed.enabled=true but jax.distributed.initialize({kwargs}) failed: "
                f"{err} Set distributed.coordinator_address, num_processes and process_id "
                "(or RLCART_COORDINATOR_ADDRESS, RLCART_NUM_PROCESSES, RLCART_PROCESS_ID), or "
                "run under a scheduler JAX detects (Slurm, Open MPI, Kubernetes)"
            ) from None


def check_devices(config: TrainConfig) -> int:
    """The device count of `config.devices`; ValueError unless the batches divide into it."""
    try:
        count = device_count(config.devices)
    except ValueError as err:
        raise ValueError(f"config.{err}") from None
    for name in ("num_envs", "eval_envs"):
        value = getattr(config, name)
        require(
            value % count == 0,
            f"config.{name}",
            value,
            f"a multiple of the {count} devices of devices={config.devices!r}",
        )
    return count


# train.py's key for each TrainConfig field that the env and sweep groups fill.
_KEYS = {
    "env": "env",
    "env_overrides": "env.overrides.<field>",
    "train_overrides": "env.train_overrides.<field>",
    "randomize": "env.randomize.<field>",
    "sweep": "sweep.agent.<field>",
}
_KINDS = {
    "seed": "data (the programs' keys)",
    "env_overrides": "data (a float leaf); static (integrator, substeps, max_steps)",
    "train_overrides": "data (a float leaf); static (integrator, substeps, max_steps)",
    "randomize": "data (the ranges); static (which fields)",
    "sweep": "data (the values); static (which fields, how many values)",
}


def key_tables() -> str:
    """docs/training.md's tables of every key train.py takes: the run's (TrainConfig) and
    each built-in agent's, with defaults, what each accepts, and whether it enters the
    programs as data, shapes them (static) or steers only the host's loop."""

    def run_kind(name: str) -> str:
        return _KINDS.get(name, "host only" if name in LOOP_FIELDS else "static")

    shown = {"cache_dir": "`$XDG_CACHE_HOME/rlcart/jax` (`~/.cache/rlcart/jax`)"}
    parts = ["### The run\n", key_table(TrainConfig, kind=run_kind, keys=_KEYS, shown=shown)]
    for name in ("apg", "ppo", "shac", "sapo", "gippo"):
        parts += [f"\n### `agent={name}`\n", key_table(get_agent(name).config_cls, "agent.")]
    return "\n".join(parts)
