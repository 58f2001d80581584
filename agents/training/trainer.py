"""Training a run: `run` (what train.py calls) checks the plain config and the run
directory and calls `train`, the loop; `Trainer` builds what it runs.

`Trainer` builds the agent for one configuration and its init, chunk, evaluation,
diagnostics and video programs, each working on a leading axis of training members (seeds,
a sweep's combinations), with the run's numbers as runtime data (`Trainer.data`); they are
compiled ahead of time, or loaded from the program store (agents.training.compilation).
`log_every` updates are fused into one jitted `lax.scan` chunk, compiled once; `num_seeds`
independent seeds run in one jit with `jax.vmap`. Between chunks `train` writes TensorBoard
scalars, evaluates (agents.training.reporting), checkpoints (agents.training.run_directory)
and shows progress (agents.training.supervision). Nothing here depends on which agent is
trained.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import hashlib
import json
import math
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec
from tqdm import tqdm

import rlcart
from agents.base import AgentSpec, get_agent, registered_agents
from agents.hparams import data_fields, defaults, require
from agents.training import compilation, evaluation, run_directory
from agents.training.config import TrainConfig, check_devices, check_precision, parse_config
from agents.training.reporting import Evaluations, Tracker
from agents.training.supervision import Interrupted, Progress, Signals, Watchdog, process_age

# XLA options per program, where not XLA's defaults: the init runs once (compilation.ONCE).
_OPTIONS = {"init": compilation.ONCE}


def run(cfg: dict[str, Any], run_dir: Path) -> dict:
    """Validate the plain composed config `cfg` (agents.training.config), build the agent
    (which checks its sizes), train; the summary.

    The plain config is saved as run_dir/config.json (what evaluate.py rebuilds from).
    """
    train_config, spec, agent_config = parse_config(cfg)
    check_precision(train_config)  # before anything is written
    run_dir = Path(run_dir)
    saved = {k: v for k, v in cfg.items() if k not in ("hydra", "run_dir", "distributed")}
    lead = jax.process_index() == 0
    with run_directory.Lock(run_dir) if lead else contextlib.nullcontext():
        # Before config.json is written: the directory is this run's, and a resume changes
        # nothing it may not.
        run_directory.claim(train_config, run_dir)
        previous = run_directory.saved_config(run_dir)
        if train_config.resume and previous is not None:
            if run_directory.checkpoint_files(run_dir / "checkpoints"):
                run_directory.check_resume(previous, saved, run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        if lead:
            (run_dir / "config.json").write_text(json.dumps(saved, indent=2))
        return train(
            train_config,
            spec,
            agent_config,
            run_dir,
            _hparams(train_config, agent_config, spec.name),
        )


def train(
    config: TrainConfig, spec: AgentSpec, agent_config, run_dir: Path, hparams: dict | None = None
) -> dict:
    """Train and evaluate; write TensorBoard logs, checkpoints and summary.json to
    `run_dir`; return the summary.

    Holds the run directory's lock throughout. SIGINT or SIGTERM ends the run after the
    current chunk with a checkpoint and the summary, then raises Interrupted (a second
    signal stops at once). A run whose final evaluation is not finite raises ValueError
    after writing its summary."""
    require(
        not (config.resume and jax.process_count() > 1),
        "config.resume",
        config.resume,
        "false with several processes (a restore onto devices of several processes is not "
        "implemented)",
    )
    check_precision(config)  # a float64 run must not train in float32, nor the reverse
    lead = jax.process_index() == 0
    # Process 0 keeps the watchdog's log in the run directory; the others print to stderr.
    watch_log = Path(run_dir) / "watchdog.log" if lead else None
    with (
        run_directory.Lock(run_dir) if lead else contextlib.nullcontext(),
        Signals() as signals,
        Watchdog(config.stall_warning_s, watch_log) as watch,
    ):
        run_directory.claim(config, run_dir)
        summary = _train(config, spec, agent_config, Path(run_dir), hparams, signals, watch)
    if signals.received is not None:
        raise Interrupted(
            f"stopped by {signals.received.name} after {summary['env_steps']:,} env steps; "
            f"checkpoint {summary['checkpoint']} and summary.json written. To "
            f"continue, run the same command with resume=true run_dir={run_dir}",
            128 + int(signals.received),
        )
    if summary["diverged"]:
        raise ValueError(
            f"training diverged: every one of the first chunk's {config.log_every} updates had "
            "a non-finite gradient and was skipped, in every seed, so the run stopped there "
            f"(the final evaluation's return is {summary['final_eval']['return_mean']}); "
            f"summary.json in {str(run_dir)!r} records it. Check the physics overrides (e.g. "
            "a large dt, a huge mass or length) and the step size"
        )
    final = summary["final_eval"]
    if not all(math.isfinite(v) for v in final["return_mean"]):
        skipped = summary.get("skipped_updates")
        raise ValueError(
            f"training diverged: the final evaluation's return is {final['return_mean']}"
            + (
                f" and {skipped} of {summary['updates']} updates were skipped for non-finite "
                "gradients"
                if skipped is not None
                else ""
            )
            + f"; summary.json in {str(run_dir)!r} records it. Check the physics overrides "
            "(e.g. a large dt) and the step size"
        )
    return summary


def _train(
    config: TrainConfig,
    spec: AgentSpec,
    agent_config,
    run_dir: Path,
    hparams: dict | None,
    signals: Signals,
    watch: Watchdog,
) -> dict:
    progress = Progress(start=time.perf_counter(), startup_s=process_age())
    store = compilation.open_store(config, spec, agent_config)  # before the first program
    trainer = Trainer(config, spec, agent_config)
    seed_keys = trainer.seed_keys()
    compile_start = time.perf_counter()
    programs: dict[str, dict] = {}
    with watch.waiting("compiling the programs and running the init (JAX's compile)"):
        state, chunk, evaluate = trainer.compile(seed_keys, programs, store)
        evaluations = Evaluations(trainer, evaluate, run_dir, seed_keys, state, programs, store)
    compile_s = time.perf_counter() - compile_start
    ckpt_dir = run_dir / "checkpoints"
    state = _restore(config, ckpt_dir, state, progress)
    # With several processes (jax.distributed) every process runs the same loop, since each
    # jitted call spans all of them; only process 0 writes logs, videos and checkpoints.
    lead = jax.process_index() == 0
    # A resumed run's events after its checkpoint (written by the process that was stopped)
    # are purged, so that no step appears twice.
    purge = progress.env_steps + 1 if progress.first_chunk > 0 else None
    tracker = Tracker(trainer.member_dirs(run_dir), enabled=lead, purge_step=purge)
    tracker.scalar_once("perf/compile_s", compile_s, progress.env_steps)
    evaluations.tracker = tracker
    bar = tqdm(
        total=trainer.num_updates * trainer.steps_per_update,
        initial=progress.env_steps,
        unit="step",
        unit_scale=True,
        disable=not (config.progress and lead),
        dynamic_ncols=True,
    )
    for c in range(progress.first_chunk, trainer.num_chunks):
        state = _train_chunk(chunk, state, c, trainer, progress, tracker, bar, watch)
        is_last = c == trainer.num_chunks - 1
        if (c + 1) % config.eval_every == 0 or is_last:
            with watch.waiting(f"the evaluation after chunk {c}"):
                evaluations(state, c, progress)
        stop = config.stop_when_solved and _stop_met(config, progress)
        stop = stop or signals.received is not None or progress.diverged
        if (config.checkpoint_every and (c + 1) % config.checkpoint_every == 0) or is_last or stop:
            with watch.waiting(f"writing the checkpoint after chunk {c}"):
                tracker.flush()  # the events up to this checkpoint are on disk before it is
                saved = run_directory.save_checkpoint(ckpt_dir, c, state, progress.meta(), lead)
            progress.checkpoint = saved.name
        if stop:
            break
    bar.close()
    if progress.final_eval is None:  # resumed after the last chunk: evaluate what was restored
        progress.final_eval = evaluations.final(state, progress.last_chunk)
    summary = _summary(trainer, spec, progress, compile_s, state)
    summary["programs"] = programs
    summary["interrupted"] = None if signals.received is None else signals.received.name
    summary["checkpoint"] = progress.checkpoint
    summary["skipped_updates"] = progress.skipped_updates
    summary["diverged"] = progress.diverged
    summary["updates"] = (progress.last_chunk + 1) * config.log_every
    sessions = [
        {**(hparams or {}), **{f"agent.{k}": v for k, v in combination.items()}, "seed": seed}
        for combination, seed in trainer.members
    ]
    tracker.close(sessions, progress.final_eval, progress.env_steps, hparams_schema())
    if config.sweep:
        combinations = _sweep_summaries(trainer, summary, progress)
        summary["sweep"] = {
            "fields": [name for name, _ in config.sweep],
            "combinations": [
                {k: c[k] for k in ("name", "values", "return_mean", "success", "solved")}
                for c in combinations
            ],
            "best": max(combinations, key=lambda c: _nan_low(c["return_mean"]))["name"],
        }
        if lead:
            for combination in combinations:
                folder = trainer.combination_dir(run_dir, combination["values"])
                _write_json(folder / "summary.json", combination)
    if lead:
        _write_json(run_dir / "summary.json", summary)
    return summary


def _restore(config: TrainConfig, ckpt_dir: Path, state, progress: Progress):
    """The state to start from: the latest checkpoint's when resuming, else `state`."""
    if not config.resume:
        return state
    found = run_directory.latest_checkpoint(ckpt_dir)
    if found is None:
        print(f"resume=true but {ckpt_dir} has no checkpoint: starting afresh")
        return state
    state, meta = run_directory.restore_checkpoint(found, state)
    progress.first_chunk, progress.env_steps = meta["chunk"] + 1, meta["env_steps"]
    progress.last_chunk = meta["chunk"]
    progress.elapsed_before = meta.get("elapsed_s", 0.0)
    progress.solved_at = meta.get("solved")
    progress.solved_combinations = meta.get("solved_combinations")
    progress.run_id = meta.get("run_id") or progress.run_id
    return state


def _train_chunk(chunk, state, c: int, trainer: Trainer, progress: Progress, tracker, bar, watch):
    """Run chunk `c`, log its metrics (indexed by env steps) and its speed."""
    config = trainer.config
    t0 = time.perf_counter()
    with watch.waiting(f"chunk {c} ({config.log_every} updates; device_get of its metrics)"):
        state, metrics = chunk(state)
        metrics = jax.device_get(metrics)
    dt = time.perf_counter() - t0
    progress.train_s += dt
    progress.last_chunk = c
    steps = (c * config.log_every + np.arange(1, config.log_every + 1)) * trainer.steps_per_update
    progress.env_steps = int(steps[-1])
    if "train/skipped_updates" in metrics:  # a running count: its last value, worst seed
        counts = metrics["train/skipped_updates"][..., -1]
        progress.skipped_updates = int(np.max(counts))
        # Every update of a fresh run's first chunk skipped, in every seed: nothing it could
        # do with the rest of its budget would train (a physics override that blows up).
        progress.diverged = c == 0 and int(np.min(counts)) >= config.log_every
    tracker.scalars(metrics, steps)
    rate = config.log_every * trainer.steps_per_update / dt
    tracker.scalar_once("perf/env_steps_per_s", rate, progress.env_steps)
    returns = np.asarray(metrics.get("train/episode_return", np.nan))
    ret = np.nanmean(returns) if np.isfinite(returns).any() else np.nan
    bar.set_postfix(steps_per_s=f"{rate:.3g}", ret=f"{ret:.4g}")
    bar.update(config.log_every * trainer.steps_per_update)
    return state


def _stop_met(config: TrainConfig, progress: Progress) -> bool:
    """Whether stop_when_solved ends the run now: solved (the task's bar, at some
    evaluation) and, where `stop_success` is set, every member's success at the latest
    evaluation at least that."""
    if progress.solved_at is None:
        return False
    if config.stop_success is None:
        return True
    if progress.final_eval is None:  # resumed, and no evaluation since
        return False
    return bool(np.all(np.asarray(progress.final_eval["success"]) >= config.stop_success))


def _summary(trainer: Trainer, spec: AgentSpec, progress: Progress, compile_s, state) -> dict:
    config = trainer.config
    age = progress.since_process_start()
    chunks_run = progress.last_chunk - progress.first_chunk + 1
    return {
        "env": config.env,
        "agent": spec.name,
        "num_seeds": config.num_seeds,
        "num_members": trainer.num_members,
        "env_steps": progress.env_steps,
        "chunks_run": chunks_run,
        "compile_s": compile_s,
        "train_s": progress.train_s,
        "eval_s": progress.eval_s,
        "wall_s": time.perf_counter() - progress.start,
        "elapsed_s": progress.elapsed(),  # with the processes a resume continues
        "startup_s": progress.startup_s,
        "process_s": age,
        # Unix time of the process's start: plot.py's wall-clock origin.
        "process_start": None if age is None else time.time() - age,
        "env_steps_per_s": chunks_run
        * config.log_every
        * trainer.steps_per_update
        / max(progress.train_s, 1e-9),
        "solved": progress.solved_at,
        "final_eval": {k: np.asarray(v).tolist() for k, v in progress.final_eval.items()},
        "devices": trainer.device_count,
        "processes": jax.process_count(),
        "policy_checksum": policy_checksum(trainer, state),
    }


def _sweep_summaries(trainer: Trainer, summary: dict, progress: Progress) -> list[dict]:
    """One summary per combination of a sweep: its values, seeds, final evaluation (lists
    over its seeds) and their means, and when it was solved."""
    seeds = trainer.config.num_seeds
    out = []
    for c, values in enumerate(trainer.combinations):
        final = {k: v[c * seeds : (c + 1) * seeds] for k, v in summary["final_eval"].items()}
        out.append(
            {
                "name": trainer.combination_name(values),
                "agent": summary["agent"],
                "env": summary["env"],
                "values": values,
                "seeds": [seed for _, seed in trainer.members[c * seeds : (c + 1) * seeds]],
                "env_steps": summary["env_steps"],
                "process_start": summary["process_start"],
                "return_mean": float(np.mean(final["return_mean"])),
                "success": float(np.mean(final["success"])),
                "final_eval": final,
                "solved": (progress.solved_combinations or [None] * len(trainer.combinations))[c],
            }
        )
    return out


def _nan_low(value: float) -> float:
    return -math.inf if not math.isfinite(value) else value


def _write_json(path: Path, data: dict) -> None:
    """run_directory.strict_report(data) written to `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(run_directory.strict_report(data), indent=2, allow_nan=False))


def summary_line(summary: dict) -> str:
    """The line train.py prints at the end of a run."""
    ev, solved = summary["final_eval"], summary["solved"]
    mean = lambda values: sum(values) / len(values)
    solved_text = (
        f"solved at {solved['env_steps']:,} steps, {solved['wall_s']:.1f} s"
        if solved
        else "not solved"
    )
    timing = (
        f"{summary['env_steps']:,} env steps in {summary['wall_s']:.1f} s (compile "
        f"{summary['compile_s']:.1f} s, {summary['env_steps_per_s']:,.0f} steps/s)"
    )
    sweep = summary.get("sweep")
    if sweep:
        best = next(c for c in sweep["combinations"] if c["name"] == sweep["best"])
        count = len(sweep["combinations"])
        when = best["solved"]
        best_solved = f"solved at {when['env_steps']:,} steps" if when else "not solved"
        return (
            f"{summary['agent']} on {summary['env']}: {count} combinations x "
            f"{summary['num_seeds']} seeds, {timing} per member; best {best['name']}: eval "
            f"return {best['return_mean']:.1f}, success {best['success']:.3f}, "
            f"{best_solved}"
        )
    return (
        f"{summary['agent']} on {summary['env']}: eval return {mean(ev['return_mean']):.1f}, "
        f"success {mean(ev['success']):.3f}, {timing}, {solved_text}"
    )


def _hparams(train_config: TrainConfig, agent_config, agent: str) -> dict:
    """The run's hyperparameters for TensorBoard: the agent's name and every field of its
    config (`agent.<field>`), and the run-level keys that change what is trained (the
    RESUMABLE ones only change how a run is watched and are left out; `seed` is per seed:
    Tracker.close adds the one each run used)."""
    hparams = {"agent": agent}
    hparams.update({f"agent.{k}": _hparam_value(v) for k, v in vars(agent_config).items()})
    hparams.update(
        {
            k: v
            for k, v in vars(train_config).items()
            if isinstance(v, int | float | str | bool)
            and k not in run_directory.RESUMABLE
            and k != "seed"
        }
    )
    return hparams


def _hparam_value(value):
    """A value TensorBoard's hparams plugin shows: numbers, strings and booleans as they
    are, tuples and None as text."""
    return value if isinstance(value, int | float | str | bool) else str(value)


def hparams_schema() -> dict:
    """Every registered agent's fields (`agent.<field>`: its default), so that runs of
    different agents share one HParams table."""
    schema = {"agent": "", "seed": 0}
    for name in registered_agents():
        fields = defaults(get_agent(name).config_cls)
        schema.update({f"agent.{k}": _hparam_value(v) for k, v in fields.items()})
    return schema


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
        # The training envs' params: train_overrides on top of the nominal ones, and with
        # domain randomisation each env's own physics, drawn once from the ranges (checked
        # here, on the host); evaluation uses the nominal parameters.
        self.train_params = self.env_params
        if config.train_overrides:
            self.train_params = env.task.system.make_params(
                self.env_params, **dict(config.train_overrides)
            )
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
        # The agent fields that hold one value per member in the programs (none for one).
        self.swept = tuple(name for name, _ in config.sweep) if self.num_members > 1 else ()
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
        that a run changing only them compiles nothing new: {"agent": the agent config
        itself (a pytree, agents.hparams.register_pytree: the data fields its leaves, a
        swept one [num_members]; the static fields in its structure), "env": the nominal
        parameters (evaluation), "train": the training envs' (per env when randomised)}.
        Inside a program the agent's factory gets its member's config. The seeds
        enter as the programs' keys. With several devices, each is replicated on every
        device of the env mesh."""
        agent = jax.tree.map(jnp.asarray, self.agent_config)
        swept = {n: jnp.asarray([c[n] for c, _ in self.members]) for n in self.swept}
        agent = dataclasses.replace(agent, **swept)
        env, train = (jax.tree.map(jnp.asarray, p) for p in (self.env_params, self.train_params))
        data = {"agent": agent, "env": env, "train": train}
        if self.device_count > 1:
            replicated = NamedSharding(rlcart.vec.env_mesh(self.device_count), PartitionSpec())
            data = jax.device_put(data, replicated)
        return data

    def _build(self, agent_config, train_params):
        return self.spec.factory(agent_config, self.venv, train_params, self.config.total_steps)

    def seed_keys(self):
        return jax.vmap(jax.random.key)(jnp.asarray([seed for _, seed in self.members]))

    @staticmethod
    def combination_name(combination: dict[str, float]) -> str:
        """'learning_rate=0.003,lr_decay=0.99': a combination's folder and run name."""
        return ",".join(f"{name}={value:g}" for name, value in combination.items())

    def member_policy(self, state, member: int = 0):
        """Member `member`'s policy parameters in `state` (which has the members' leading
        axis): by default seed 0's, which diagnostics, videos and the robustness grid follow."""
        return jax.tree.map(lambda x: x[member], self.agent.policy_params(state))

    def _per_seed(self, fn):
        """fn(agent, data, *args) over one member -> (data, *args) over a leading
        [num_members] axis of args and of data["agent"] (vmap if > 1): each member's agent
        is built from its own config."""

        def member(data, *args):
            return fn(self._build(data["agent"], data["train"]), data, *args)

        if self.num_members == 1:
            return lambda data, *args: jax.tree.map(
                lambda x: x[None], member(data, *_first_seed(args))
            )
        unmapped = jax.tree.map(lambda _: None, self.data["agent"])
        swept = dataclasses.replace(unmapped, **{name: 0 for name in self.swept})

        def batched(data, *args):
            in_axes = ({"agent": swept, "env": None, "train": None},) + (0,) * len(args)
            return jax.vmap(member, in_axes=in_axes)(data, *args)

        return batched

    def _member0(self, data: dict):
        """Member 0's agent inside a program (diagnostics and videos follow seed 0)."""
        agent = data["agent"]
        agent = dataclasses.replace(agent, **{n: getattr(agent, n)[0] for n in self.swept})
        return self._build(agent, data["train"])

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
                _first_seed(agent.policy_params(state)),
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

    def compile(self, seed_keys, timings: dict, store: compilation.ProgramStore | None = None):
        """(initial state, chunk, evaluate), compiled ahead of time for the state's shapes and
        shardings (the env batch split across devices), or loaded from `store`; they cannot
        recompile. The three are lowered here, one after the other, and compiled on threads:
        the init beside the chunk's lowering, the evaluation after the chunk's compile, so
        that it compiles while the first chunk runs (`evaluate` waits for it at its first
        call). Each program's lowering and compile times and cache outcomes go into
        `timings`."""
        data, index = self.data, jnp.int32(0)
        pool = concurrent.futures.ThreadPoolExecutor(3, "xla-compile")
        compiler = compilation.Compiler(store, timings, pool)
        try:
            state, init, chunk, evaluate = self._programs(compiler, data, seed_keys, index)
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
        compiler.keep("init", (data, seed_keys), init)
        compiler.keep("chunk", (data, state), chunk)
        eval_args = (data, state, seed_keys, index)
        evaluate = compilation.Pending(
            evaluate, lambda compiled: compiler.keep("evaluate", eval_args, compiled)
        )
        return state, functools.partial(chunk, data), functools.partial(evaluate, data)

    def _programs(self, compiler: compilation.Compiler, data, seed_keys, index):
        """(initial state, init, chunk, evaluate (may be a Future)): each from the store, the
        chunk and the evaluation by their config keys once a stored init has given the
        state; else lowered for the state's shapes (jax.eval_shape) while the init compiles,
        and compiled on the compiler's pool."""
        init_fn, chunk_fn, eval_fn = self.init_fn(), self.chunk_fn(None), self.chunk_eval_fn()
        init_args = (data, seed_keys)
        init = compiler.stored("init", init_fn, init_args, _OPTIONS["init"])
        state = chunk = evaluate = None
        if init is not None:
            state = abstract = init(*init_args)
            chunk = compiler.stored("chunk", chunk_fn, (data, state))
            evaluate = compiler.stored("evaluate", eval_fn, (data, state, seed_keys, index))
        else:
            init = compiler.compile("init", init_fn, init_args, _OPTIONS["init"])
            abstract = jax.eval_shape(init_fn, *init_args)
            if self.device_count > 1:  # the chunk keeps the state's shardings: the init's
                shardings = _result(init).output_shardings
                abstract = jax.tree.map(
                    lambda a, s: jax.ShapeDtypeStruct(
                        a.shape, a.dtype, sharding=s, weak_type=a.weak_type
                    ),
                    abstract,
                    shardings,
                )
                chunk_fn = self.chunk_fn(shardings)
        if chunk is None:
            chunk = compiler.compile("chunk", chunk_fn, (data, abstract))
        if evaluate is None:
            args = (data, abstract, seed_keys, index)
            evaluate = compiler.compile("evaluate", eval_fn, args, after=chunk)
        init, chunk = _result(init), _result(chunk)
        if state is None:
            state = init(*init_args)
        return state, init, chunk, evaluate


def _result(program):
    """A compiled program, waiting for its compile where it is a Future."""
    return program.result() if isinstance(program, concurrent.futures.Future) else program


def _first_seed(tree):
    return jax.tree.map(lambda x: x[0], tree)


def policy_checksum(trainer: Trainer, state) -> str:
    """sha256 of every seed's policy parameters: equal across processes of one run."""
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(jax.device_get(trainer.agent.policy_params(state))):
        digest.update(np.ascontiguousarray(leaf).tobytes())
    return digest.hexdigest()
