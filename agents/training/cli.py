"""The command line's Hydra glue, shared by train.py, evaluate.py and plot.py: the only
module of the library that imports Hydra or OmegaConf.

Every default lives in a dataclass (TrainConfig, each agent's config, EvaluateConfig,
PlotConfig); `store_train_schemas` and `store` put them in Hydra's ConfigStore, so the YAML files in
`configs/` hold only the defaults lists, Hydra's own settings and the tuned overrides of
`configs/tuned/`. The agent group has one entry per registered agent (built-ins, imports
and entry points), the env group one per registered task. A composed config becomes a
plain dict once (`OmegaConf.to_container(cfg, resolve=True)`), and only that reaches the
library; a ValueError from it ends the command with status 2 and its message, a run stopped
by a signal with 128 + its number and the line saying how to resume it.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

import rlcart
from agents.base import get_agent, registered_agents
from agents.hparams import defaults
from agents.training.config import ENV_FIELDS, TrainConfig
from agents.training.supervision import Interrupted


def store(name: str, config_cls: type) -> None:
    """Register `config_cls`'s defaults as the primary-config node `name` (idempotent)."""
    ConfigStore.instance().store(name=name, node=defaults(config_cls))


def store_train_schemas() -> None:
    """Register train.py's nodes (idempotent): `train_schema` (TrainConfig's run-level
    keys), one `agent` group entry per registered agent, one `env` entry per task."""
    store = ConfigStore.instance()
    train = {k: v for k, v in defaults(TrainConfig).items() if k not in ENV_FIELDS}
    # sweep.agent.<field>=[...] needs no "+": every agent's fields are in the schema (null:
    # not swept); parse_sweep refuses, by name, a field that is not this agent's or not one
    # of its data fields.
    fields = {
        f.name: None
        for n in registered_agents()
        for f in dataclasses.fields(get_agent(n).config_cls)
    }
    train["sweep"] = {"agent": dict(sorted(fields.items()))}
    store.store(name="train_schema", node=train)
    for name in registered_agents():
        node = {"name": name, **defaults(get_agent(name).config_cls)}
        store.store(group="agent", name=name, node=node)
    for name in rlcart.registered():
        system = rlcart.get_task(name).system
        # Every float field can be randomised per env: env.randomize.<field>=[low,high].
        randomizable = dict.fromkeys(f for f in system.field_names if f not in system.static_fields)
        # Every parameter can be overridden (null: the task's value), so that
        # env.overrides.pole_mass=0.2 and env.overrides={pole_mass:0.2} need no "+".
        overridable = dict.fromkeys(system.field_names)
        node = {
            "name": name,
            "overrides": overridable,
            "train_overrides": overridable,
            "randomize": randomizable,
        }
        store.store(group="env", name=name, node=node)


def compose_config(config_dir: Path, *overrides: str, config_name: str = "config") -> dict:
    """The plain config train.py would compose from `config_dir` with `overrides`, without
    Hydra's runtime keys (`run_dir`, an interpolation of it, is left out): what tests and
    benchmarks pass to `run`."""
    store_train_schemas()
    with initialize_config_dir(config_dir=str(Path(config_dir).resolve()), version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=list(overrides))
    out = OmegaConf.to_container(cfg, resolve=False)
    out.pop("run_dir", None)
    return out


def plain(cfg: DictConfig) -> dict[str, Any]:
    """The composed config as plain containers, interpolations resolved, Hydra's own
    settings left out."""
    out = OmegaConf.to_container(cfg, resolve=True)
    out.pop("hydra", None)
    return out


def run_dir(cfg: DictConfig) -> Path:
    """This job's run directory: `run_dir`, or in a multirun Hydra's folder for the job."""
    hydra_config = HydraConfig.get()
    if hydra_config.mode == RunMode.MULTIRUN:
        return Path(hydra_config.runtime.output_dir)
    return Path(cfg.run_dir).absolute()


def exit_on_error(job: Callable[[], Any], *quiet_loggers: str) -> Any:
    """job(), with `quiet_loggers` at WARNING (Hydra sets the root logger to INFO); a
    ValueError ends the process with status 2 and its message on stderr."""
    for name in quiet_loggers:
        logging.getLogger(name).setLevel(logging.WARNING)
    try:
        return job()
    except Interrupted as stopped:
        print(stopped, file=sys.stderr)
        sys.exit(stopped.exit_code)
    except KeyboardInterrupt:  # a second SIGINT or SIGTERM: no checkpoint of the last chunk
        print(
            "stopped at once (asked twice); resume=true continues from the last checkpoint",
            file=sys.stderr,
        )
        sys.exit(130)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
