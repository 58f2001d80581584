"""Train an agent: `python train.py agent=apg num_envs=4096` (Hydra overrides).

This is the only module that touches Hydra/OmegaConf: the composed config becomes frozen
dataclasses once, here, and bad values stop the run before anything is compiled.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from agents.base import AgentSpec, config_from_dict, get_agent, require
from agents.driver import TrainConfig, train

_NOT_TRAIN_KEYS = ("agent", "env", "run_dir", "distributed")
_DISTRIBUTED_KEYS = ("enabled", "coordinator_address", "num_processes", "process_id")


def start_runtime(cfg: dict[str, Any]) -> None:
    """What must happen before JAX starts: on a CPU, one device per core when `devices` is
    set (rlcart.use_cpu_cores; only the CPU backend's count, so harmless on a GPU), and
    `jax.distributed.initialize` when `distributed.enabled` (the fields left null are
    found by JAX from the cluster's environment: Slurm, Open MPI, Kubernetes, ...)."""
    import os

    import jax

    import rlcart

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
        rlcart.use_cpu_cores()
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


def parse_config(cfg: dict[str, Any]) -> tuple[TrainConfig, AgentSpec, Any]:
    """Plain dict of the composed config -> (TrainConfig, agent spec, agent config).

    Raises ValueError naming the key, the value and what is accepted.
    """
    import rlcart

    env = dict(cfg.get("env") or {})
    env_name = env.pop("name", None)
    require(
        env_name in rlcart.registered(),
        "env.name",
        env_name,
        f"one of {', '.join(rlcart.registered())}",
    )
    overrides = env.pop("overrides", None) or {}
    rlcart.make(env_name, **overrides)  # checks every override now, on the host
    ranges = {k: v for k, v in (env.pop("randomize", None) or {}).items() if v is not None}
    for name, bounds in ranges.items():
        require(
            isinstance(bounds, list | tuple) and len(bounds) == 2,
            f"env.randomize.{name}",
            bounds,
            "a pair [low, high]",
        )
    top = {k: v for k, v in cfg.items() if k not in _NOT_TRAIN_KEYS}
    top.update(
        env=env_name,
        env_overrides=tuple(sorted(overrides.items())),
        randomize=tuple(sorted((k, tuple(v)) for k, v in ranges.items())),
        solved_metric=env.pop("solved_metric", ""),
        solved_threshold=env.pop("solved_threshold", 0.0),
    )
    if env:
        raise ValueError(
            f"unknown key env.{sorted(env)[0]}; valid keys are: name, "
            "overrides, randomize, solved_metric, solved_threshold"
        )
    train_config = config_from_dict(TrainConfig, top, where="config")
    agent = dict(cfg.get("agent") or {})
    spec = get_agent(agent.pop("name", None))
    agent_config = config_from_dict(spec.config_cls, agent, where="agent")
    return train_config, spec, agent_config


def run(cfg: dict[str, Any], run_dir: Path) -> dict:
    """Validate `cfg`, build the agent (which checks its sizes), train; the summary.

    The plain config is saved as run_dir/config.json (what evaluate.py rebuilds from).
    """
    import jax

    train_config, spec, agent_config = parse_config(cfg)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    saved = {k: v for k, v in cfg.items() if k not in ("hydra", "run_dir", "distributed")}
    if jax.process_index() == 0:
        (run_dir / "config.json").write_text(json.dumps(saved, indent=2))
    hparams = {
        f"agent.{k}": str(v) if isinstance(v, tuple) else v for k, v in vars(agent_config).items()
    }
    hparams.update(
        {k: v for k, v in vars(train_config).items() if isinstance(v, int | float | str | bool)}
    )
    return train(train_config, spec, agent_config, run_dir, hparams)


def _one_line(summary: dict) -> str:
    ev = summary["final_eval"]
    mean = lambda v: sum(v) / len(v)
    solved = summary["solved"]
    solved_text = (
        f"solved at {solved['env_steps']:,} steps, {solved['wall_s']:.1f} s"
        if solved
        else "not solved"
    )
    return (
        f"{summary['agent']} on {summary['env']}: eval return {mean(ev['return_mean']):.1f}, "
        f"success {mean(ev['success']):.3f}, {summary['env_steps']:,} env steps in "
        f"{summary['wall_s']:.1f} s (compile {summary['compile_s']:.1f} s, "
        f"{summary['env_steps_per_s'] / 1e6:.2f} M steps/s), {solved_text}"
    )


@hydra.main(config_path="configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    logging.getLogger("jax").setLevel(logging.WARNING)  # Hydra sets the root logger to INFO
    try:
        plain = OmegaConf.to_container(cfg, resolve=True)
        start_runtime(plain)
        summary = run(plain, run_dir)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    print(_one_line(summary))
    if summary["processes"] > 1:  # identical in every process: they train one model together
        print(f"policy checksum: {summary['policy_checksum']}")
    print(f"run directory: {run_dir}")


if __name__ == "__main__":
    main()
