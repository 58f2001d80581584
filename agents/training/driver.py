"""The training loop: `train` runs a `Trainer`'s compiled chunks (agents.training.trainer),
and between them writes TensorBoard scalars, evaluates (agents.training.records),
checkpoints and shows progress; `run` is what train.py calls.

`log_every` updates are fused into one jitted `lax.scan` chunk, compiled ahead of time
once; `num_seeds` independent seeds run in one jit with `jax.vmap`. Nothing here depends
on which agent is trained.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np
from tqdm import tqdm

from agents.base import AgentSpec, get_agent, registered_agents
from agents.hparams import defaults, require
from agents.training import checkpoint, rundir
from agents.training import programs as programs_lib
from agents.training.config import (
    TrainConfig,
    parse_config,
)
from agents.training.progress import Progress, process_age
from agents.training.records import Evaluations
from agents.training.signals import Signals
from agents.training.tracking import Tracker
from agents.training.trainer import Trainer, policy_checksum
from agents.training.watchdog import Watchdog


def _restore(config: TrainConfig, ckpt_dir: Path, state, progress: Progress):
    """The state to start from: the latest checkpoint's when resuming, else `state`."""
    if not config.resume:
        return state
    found = checkpoint.latest(ckpt_dir)
    if found is None:
        print(f"resume=true but {ckpt_dir} has no checkpoint: starting afresh")
        return state
    state, meta = checkpoint.restore(found, state)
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


def train(
    config: TrainConfig, spec: AgentSpec, agent_config, run_dir: Path, hparams: dict | None = None
) -> dict:
    """Train and evaluate; write TensorBoard logs, checkpoints and summary.json to
    `run_dir`; return the summary.

    Holds the run directory's lock throughout. SIGINT or SIGTERM ends the run after the
    current chunk with a checkpoint and the summary, then raises rundir.Interrupted (a
    second signal stops at once). A run whose final evaluation is not finite raises
    ValueError after writing its summary."""
    require(
        not (config.resume and jax.process_count() > 1),
        "config.resume",
        config.resume,
        "false with several processes (a restore onto devices of several processes is not "
        "implemented)",
    )
    lead = jax.process_index() == 0
    # Process 0 keeps the watchdog's log in the run directory; the others print to stderr.
    watch_log = Path(run_dir) / "watchdog.log" if lead else None
    with (
        rundir.Lock(run_dir) if lead else contextlib.nullcontext(),
        Signals() as signals,
        Watchdog(config.stall_warning_s, watch_log) as watch,
    ):
        rundir.claim(config, run_dir)
        summary = _train(config, spec, agent_config, Path(run_dir), hparams, signals, watch)
    if signals.received is not None:
        raise rundir.Interrupted(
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
    store = programs_lib.open_store(config, spec, agent_config)  # before the first program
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
                saved = checkpoint.save(ckpt_dir, c, state, progress.meta(), lead)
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


def _nan_low(value: float) -> float:
    return -math.inf if not math.isfinite(value) else value


def _write_json(path: Path, data: dict) -> None:
    """rundir.strict_report(data) written to `path`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rundir.strict_report(data), indent=2, allow_nan=False))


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


def run(cfg: dict[str, Any], run_dir: Path) -> dict:
    """Validate the plain composed config `cfg` (agents.training.config), build the agent
    (which checks its sizes), train; the summary.

    The plain config is saved as run_dir/config.json (what evaluate.py rebuilds from).
    """
    train_config, spec, agent_config = parse_config(cfg)
    run_dir = Path(run_dir)
    saved = {k: v for k, v in cfg.items() if k not in ("hydra", "run_dir", "distributed")}
    lead = jax.process_index() == 0
    with rundir.Lock(run_dir) if lead else contextlib.nullcontext():
        # Before config.json is written: the directory is this run's, and a resume changes
        # nothing it may not.
        rundir.claim(train_config, run_dir)
        previous = rundir.saved_config(run_dir)
        if train_config.resume and previous is not None:
            if checkpoint.files(run_dir / "checkpoints"):
                rundir.check_resume(previous, saved, run_dir)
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


def _hparam_value(value):
    """A value TensorBoard's hparams plugin shows: numbers, strings and booleans as they
    are, tuples and None as text."""
    return value if isinstance(value, int | float | str | bool) else str(value)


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
            if isinstance(v, int | float | str | bool) and k not in rundir.RESUMABLE and k != "seed"
        }
    )
    return hparams


def hparams_schema() -> dict:
    """Every registered agent's fields (`agent.<field>`: its default), so that runs of
    different agents share one HParams table."""
    schema = {"agent": "", "seed": 0}
    for name in registered_agents():
        fields = defaults(get_agent(name).config_cls)
        schema.update({f"agent.{k}": _hparam_value(v) for k, v in fields.items()})
    return schema
