"""The compiled programs of a training run: `Trainer` builds the agent for one
configuration and its init, chunk, evaluation, diagnostics and video programs, each
working on a leading axis of training members (seeds, a sweep's combinations), with the
run's numbers as runtime data (`Trainer.data`). agents.training.programs compiles them or
loads them from the program store."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import hashlib
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

import rlcart
from agents.base import AgentSpec
from agents.hparams import data_fields, require
from agents.training import evaluation
from agents.training import programs as programs_lib
from agents.training.config import (
    TrainConfig,
    check_devices,
)
from agents.training.programs import ProgramStore

# XLA options per program, where not XLA's defaults: the init runs once (programs.ONCE).
_OPTIONS = {"init": programs_lib.ONCE}


def first_seed(tree):
    return jax.tree.map(lambda x: x[0], tree)


class Trainer:
    """Builds the agent and its compiled functions for one configuration.

    Every compiled function works on a leading axis of `num_members` training members: each
    combination of the swept values (config.sweep) times each of the `num_seeds` seeds, the
    seed varying fastest. Member m trains combination m // num_seeds with seed
    `seed + m % num_seeds`; without a sweep the members are the seeds."""

    def __init__(self, config: TrainConfig, spec: AgentSpec, agent_config):
        self.config = config
        env, self.env_params = rlcart.make(config.env, **dict(config.env_overrides))
        self.task = env.task
        for metric, _ in self.task.solved:
            require(
                metric in evaluation.EVAL_METRICS,
                f"task {self.task.name!r}: solved metric",
                metric,
                f"one of {', '.join(evaluation.EVAL_METRICS)}",
            )
        self.device_count = check_devices(config)
        # The env batch is split across the devices (rlcart.VecEnv's shard_map); parameters
        # and optimiser state stay replicated: they are small, and every device needs all
        # of them for its envs' forward and backward passes. XLA reduces the gradients and
        # metrics (means over envs) across devices inside the jitted update.
        self.venv = rlcart.VecEnv(env, config.num_envs, config.devices)
        self.eval_venv = rlcart.VecEnv(env, config.eval_envs, config.devices)
        # The training envs' params: train_overrides on top (checked by parse_config), and
        # with domain randomisation each env's own physics, drawn once from the ranges
        # (checked here, on the host); evaluation uses the nominal parameters.
        self.train_params = rlcart.make(
            config.env, **{**dict(config.env_overrides), **dict(config.train_overrides)}
        )[1]
        if config.randomize:
            key = jax.random.key(config.seed + 0x0D0)
            self.train_params = rlcart.randomize(
                key, self.train_params, dict(config.randomize), config.num_envs
            )
        self.spec = spec
        self.combinations = config.combinations()
        # (combination, seed) of each member, the seed varying fastest.
        self.members = [
            (combination, config.seed + k)
            for combination in self.combinations
            for k in range(config.num_seeds)
        ]
        self.num_members = len(self.members)
        self.agent_config = dataclasses.replace(agent_config, **self.combinations[0])
        self.swept = tuple(name for name, _ in config.sweep)
        self.data = self._data()
        # The factory (and its config checks) runs before anything is compiled. With a
        # sweep, this is member 0's agent: its steps_per_update, act and policy_params
        # (which no float field changes) serve every member. Inside the programs the agent
        # is built again from `data`.
        self.agent = self._build(self.agent_config, self.train_params)
        self.steps_per_update = self.agent.steps_per_update
        self.num_updates = max(1, math.ceil(config.total_steps / self.steps_per_update))
        self.num_chunks = math.ceil(self.num_updates / config.log_every)

    def member_dirs(self, run_dir: Path) -> list[Path]:
        """Each member's TensorBoard folder: tensorboard/ (one seed) or tensorboard/seed_k/;
        with a sweep, the same under sweep/<combination>/ (a run directory of its own for
        plot.py, beside its summary.json)."""
        seeds = self.config.num_seeds

        def seed_dirs(base: Path) -> list[Path]:
            return [base] if seeds == 1 else [base / f"seed_{k}" for k in range(seeds)]

        if not self.config.sweep:
            return seed_dirs(Path(run_dir) / "tensorboard")
        return [
            folder
            for combination in self.combinations
            for folder in seed_dirs(self.combination_dir(run_dir, combination) / "tensorboard")
        ]

    def combination_dir(self, run_dir: Path, combination: dict[str, float]) -> Path:
        return Path(run_dir) / "sweep" / self.combination_name(combination)

    def _data(self) -> dict:
        """The run's numbers that enter every program as runtime values, not constants, so
        that a run changing only them compiles nothing new: {"agent": the agent config's
        data fields (agents.hparams.data_fields; a swept one [num_members], the others
        scalars), "env": the nominal parameters (evaluation), "train": the training envs'
        (per env when randomised)}. The seeds enter as the programs' keys. With several
        devices, each is replicated on every device of the env mesh."""
        values = {}
        for name in data_fields(self.spec.config_cls):
            if name in self.swept and self.num_members > 1:
                values[name] = jnp.asarray([combination[name] for combination, _ in self.members])
            else:
                values[name] = jnp.asarray(getattr(self.agent_config, name))
        env, train = (jax.tree.map(jnp.asarray, p) for p in (self.env_params, self.train_params))
        data = {"agent": values, "env": env, "train": train}
        if self.device_count > 1:
            replicated = NamedSharding(rlcart.vec.env_mesh(self.device_count), PartitionSpec())
            data = jax.device_put(data, replicated)
        return data

    def _build(self, agent_config, train_params):
        return self.spec.factory(agent_config, self.venv, train_params, self.config.total_steps)

    def _agent(self, values: dict, data: dict):
        """The agent of a config whose data fields take `values` (runtime values inside a
        program), training on data["train"]."""
        return self._build(dataclasses.replace(self.agent_config, **values), data["train"])

    def seed_keys(self):
        return jax.vmap(jax.random.key)(jnp.asarray([seed for _, seed in self.members]))

    @staticmethod
    def combination_name(combination: dict[str, float]) -> str:
        """'learning_rate=0.003,lr_decay=0.99': a combination's folder and run name."""
        return ",".join(f"{name}={value:g}" for name, value in combination.items())

    def _per_seed(self, fn):
        """fn(agent, data, *args) over one member -> (data, *args) over a leading
        [num_members] axis of args (vmap if > 1), each member's agent built from its own
        data values (a sweep's vary)."""

        def member(values, data, *args):
            return fn(self._agent(values, data), data, *args)

        if self.num_members == 1:
            return lambda data, *args: jax.tree.map(
                lambda x: x[None], member(data["agent"], data, *first_seed(args))
            )
        axes = {name: 0 if name in self.swept else None for name in self.data["agent"]}

        def batched(data, *args):
            in_axes = (axes, None) + (0,) * len(args)
            return jax.vmap(member, in_axes=in_axes)(data["agent"], data, *args)

        return batched

    def _member0(self, data: dict):
        """Member 0's agent inside a program (diagnostics and videos follow seed 0)."""
        values = {k: v[0] if k in self.swept and v.ndim else v for k, v in data["agent"].items()}
        return self._agent(values, data)

    def init_fn(self):
        """jitted (data, seed_keys [num_members]) -> the initial state."""
        return jax.jit(self._per_seed(lambda agent, data, key: agent.init(key)))

    def chunk_fn(self, shardings=None):
        """jitted (data, state) -> (state, metrics) over `log_every` updates; with `shardings`
        (the initial state's), the state keeps them from chunk to chunk (the env batch split
        across devices, the rest replicated)."""

        def chunk(agent, data, state):
            del data
            return jax.lax.scan(
                lambda s, _: agent.update(s), state, None, length=self.config.log_every
            )

        if shardings is None:
            return jax.jit(self._per_seed(chunk))
        data_shardings = jax.tree.map(lambda leaf: leaf.sharding, self.data)
        return jax.jit(
            self._per_seed(chunk),
            in_shardings=(data_shardings, shardings),
            out_shardings=(shardings, None),
        )

    def _evaluate(self, agent, data, state, key):
        params = agent.policy_params(state)
        return evaluation.evaluate(self.eval_venv, data["env"], agent.act, params, key)

    def eval_fn(self):
        """jitted (data, state, keys [num_members]) -> {metric: [num_members]}
        (evaluation.evaluate)."""
        return jax.jit(self._per_seed(self._evaluate))

    def chunk_eval_fn(self):
        """jitted (data, state, seed_keys [num_members], chunk) -> {metric: [num_members]}: the
        evaluation after `chunk`, each member's key derived from its own seed inside the
        program (so a seed evaluates the same alone or among others)."""

        def run(agent, data, state, seed_key, chunk):
            key = jax.random.fold_in(jax.random.fold_in(seed_key, 0xE7A1), chunk)
            return self._evaluate(agent, data, state, key)

        per_seed = self._per_seed(run)
        return jax.jit(
            lambda data, state, seed_keys, chunk: per_seed(
                data, state, seed_keys, jnp.full(seed_keys.shape, chunk)
            )
        )

    def diagnostics_fn(self):
        """jitted (data, state, seed_keys, chunk) -> {tag: value} gradient diagnostics of
        seed 0's policy after `chunk`."""

        def run(data, state, seed_keys, chunk):
            key = jax.random.fold_in(seed_keys[0], chunk)
            agent = self._member0(data)
            return evaluation.diagnostics(
                self.eval_venv,
                data["env"],
                agent.act,
                first_seed(agent.policy_params(state)),
                key,
                self.config.diagnose_horizons,
            )

        return jax.jit(run)

    def record_fn(self):
        """jitted (data, policy_params, key) -> (states [T + 1], forces [T], length) of one
        deterministic episode of seed 0's policy (evaluation.record_episode)."""

        def run(data, policy_params, key):
            act = self._member0(data).act
            return evaluation.record_episode(self.venv.env, data["env"], act, policy_params, key)

        return jax.jit(run)

    def compile(self, seed_keys, timings: dict, store: ProgramStore | None = None):
        """(initial state, chunk, evaluate), compiled ahead of time for the state's shapes and
        shardings (the env batch split across devices), or loaded from `store`; they cannot
        recompile. The three are lowered here, one after the other, and compiled on threads:
        the init beside the chunk's lowering, the evaluation after the chunk's compile, so
        that it compiles while the first chunk runs (`evaluate` waits for it at its first
        call). Each program's lowering and compile times and cache outcomes go into
        `timings`."""
        data, index = self.data, jnp.int32(0)
        pool = concurrent.futures.ThreadPoolExecutor(3, "xla-compile")
        try:
            state, built = self._programs(data, seed_keys, index, timings, store, pool)
        except jax.errors.ConcretizationTypeError as err:
            name = self.spec.config_cls.__name__
            raise ValueError(
                f"agent {self.spec.name!r} reads one of its data fields "
                f"({', '.join(data_fields(self.spec.config_cls))}) in Python to decide what to "
                f"build, which a runtime value cannot answer: declare that field "
                f"hp(..., static=True) in {name} (agents.hparams)"
            ) from err
        finally:
            pool.shutdown(wait=False)  # the evaluation's compile may still run on it
        lowered = built.pop("lowered")
        for name, args in (("init", (data, seed_keys)), ("chunk", (data, state))):
            programs_lib.keep(
                store, name, args, built[name], timings, lowered.get(name), _OPTIONS.get(name)
            )
        eval_args = (data, state, seed_keys, index)
        evaluate = programs_lib.Pending(
            built["evaluate"],
            lambda compiled: programs_lib.keep(
                store, "evaluate", eval_args, compiled, timings, lowered.get("evaluate")
            ),
        )
        return state, functools.partial(built["chunk"], data), functools.partial(evaluate, data)

    def _programs(self, data, seed_keys, index, timings, store, pool):
        """(initial state, {name: compiled, "lowered": {name: lowered}}): each program from
        `store` (by its config key, else by its lowered text), or lowered here and compiled
        on `pool`, the chunk and the evaluation lowered for the state's shapes
        (jax.eval_shape) while the init compiles."""
        init_fn, chunk_fn, eval_fn = self.init_fn(), self.chunk_fn(None), self.chunk_eval_fn()
        device = jax.devices()[0] if self.device_count == 1 else None  # the store keeps these

        def rebuild(jitted, name, args, options=None):
            # For a stored program whose first call failed: compiled here instead.
            return lambda: programs_lib.compile_here(jitted, name, args, timings, options)

        once = _OPTIONS["init"]
        init_args = (data, seed_keys)
        found = {
            "init": programs_lib.load(
                store, "init", init_args, timings, rebuild(init_fn, "init", init_args, once)
            ),
            "lowered": {},
        }
        state = None
        if found["init"] is not None:
            state = found["init"](data, seed_keys)
            args = (data, state)
            found["chunk"] = programs_lib.load(
                store, "chunk", args, timings, rebuild(chunk_fn, "chunk", args)
            )
            args = (data, state, seed_keys, index)
            found["evaluate"] = programs_lib.load(
                store, "evaluate", args, timings, rebuild(eval_fn, "evaluate", args)
            )
            if None not in found.values():
                return state, found
            abstract, shardings = state, None  # the store holds programs on one device
        else:
            lowered = programs_lib.lower(init_fn, "init", init_args, timings)
            found["lowered"]["init"] = lowered
            found["init"] = programs_lib.load_lowered(
                store,
                "init",
                lowered,
                device,
                timings,
                rebuild(init_fn, "init", init_args, once),
                once,
            ) or programs_lib.compile_async(lowered, "init", timings, pool, once)
            abstract, shardings = jax.eval_shape(init_fn, data, seed_keys), None
            if self.device_count > 1:  # the chunk keeps the state's shardings: the init's
                shardings = found["init"].result().output_shardings
                abstract = jax.tree.map(
                    lambda a, s: jax.ShapeDtypeStruct(
                        a.shape, a.dtype, sharding=s, weak_type=a.weak_type
                    ),
                    abstract,
                    shardings,
                )
                chunk_fn = self.chunk_fn(shardings)
        if found.get("chunk") is None:
            args = (data, abstract)
            lowered = programs_lib.lower(chunk_fn, "chunk", args, timings)
            found["lowered"]["chunk"] = lowered
            found["chunk"] = programs_lib.load_lowered(
                store, "chunk", lowered, device, timings, rebuild(chunk_fn, "chunk", args)
            ) or programs_lib.compile_async(lowered, "chunk", timings, pool)
        if found.get("evaluate") is None:
            args = (data, abstract, seed_keys, index)
            lowered = programs_lib.lower(eval_fn, "evaluate", args, timings)
            found["lowered"]["evaluate"] = lowered
            chunk = found["chunk"]
            found["evaluate"] = programs_lib.load_lowered(
                store, "evaluate", lowered, device, timings, rebuild(eval_fn, "evaluate", args)
            )
            if found["evaluate"] is None:  # after the chunk's compile where that still runs
                if isinstance(chunk, concurrent.futures.Future):
                    found["evaluate"] = programs_lib.compile_after(
                        lowered, "evaluate", timings, pool, chunk
                    )
                else:
                    found["evaluate"] = programs_lib.compile_async(
                        lowered, "evaluate", timings, pool
                    )
        done = {
            name: program.result() if isinstance(program, concurrent.futures.Future) else program
            for name, program in found.items()
            if name != "evaluate"
        }
        done["evaluate"] = found["evaluate"]
        if state is None:
            state = done["init"](data, seed_keys)
        return state, done


def policy_checksum(trainer: Trainer, state) -> str:
    """sha256 of every seed's policy parameters: equal across processes of one run."""
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(jax.device_get(trainer.agent.policy_params(state))):
        digest.update(np.ascontiguousarray(leaf).tobytes())
    return digest.hexdigest()
