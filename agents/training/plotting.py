"""Learning curves of train.py runs: read their TensorBoard event files, draw one PNG.

A run directory holds one event stream per seed, written by the trainer's tensorboardX
writers: `tensorboard/` when num_seeds == 1, `tensorboard/seed_k/` otherwise (a sweep's
`sweep/<combination>/` folders are run directories of this kind, one per combination). Every
scalar is indexed by env steps per seed. Wall-clock seconds are each event's `wall_time`
minus the training process's start (`process_start` in summary.json: imports and compiles
are on the axis; time to result counts from there), or with `clock=first_event` minus the
run's first event (the writer opening, just after compilation). A resumed run's pause is on
the axis either way.

The image has two panels side by side, the metric against env steps (left) and against
wall-clock seconds (right); each run is one line, the mean over its seeds, with a shaded
band over seeds (min to max, or mean +- one standard deviation) when it has several. Runs
given the same label are pooled as the seeds of one line (one process per seed, the same
config).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from tensorboard.backend.event_processing import event_accumulator

from agents.hparams import check, from_dict, hp, require

DEFAULT_METRIC = "eval/return_mean"  # the trainer's evaluation return (evaluation.evaluate)
# Axis labels, with units, for the tags the trainer and the built-in agents log; any other
# tag is labelled with its name.
AXIS_LABELS = {
    "eval/return_mean": "evaluation return (mean over episodes)",
    "eval/return_std": "evaluation return, std over episodes",
    "eval/success": "evaluation success (fraction of episodes)",
    "eval/length_mean": "evaluation episode length (steps)",
    "train/episode_return": "training episode return (mean)",
    "train/episode_length": "training episode length (steps)",
    "train/learning_rate": "learning rate",
    "train/grad_norm": "gradient norm (before clipping)",
    "train/explained_variance": "explained variance of the value targets",
    "loss/total": "loss (each agent's optimised objective)",
    "perf/env_steps_per_s": "env steps per second",
}
SPREADS = ("minmax", "std")
CLOCKS = ("process", "first_event")  # where the wall-clock axis starts
FIGSIZE = (11.0, 4.0)  # inches; the image is FIGSIZE * dpi pixels
_FORMATS = tuple(sorted(Figure().canvas.get_supported_filetypes()))


@dataclasses.dataclass(frozen=True)
class PlotConfig:
    """What plot.py draws (its command-line keys)."""

    runs: tuple[str, ...]  # train.py run directories
    out: str = "curves.png"  # output image; the format follows the suffix
    # One legend label per run, runs sharing a label pooled as seeds of one line; (): agent
    # names from config.json.
    labels: tuple[str, ...] = ()
    metric: str = DEFAULT_METRIC  # scalar tag to plot
    spread: str = hp("minmax", choices=SPREADS)  # band over seeds: min to max, or mean +- std
    dpi: int = hp(100, ge=1, le=1000)  # pixels per inch
    log_steps: bool = False  # env steps on a log axis (agents whose budgets differ 10x)
    clock: str = hp("process", choices=CLOCKS)  # seconds from the process start or first event

    def validate(self, where: str = "") -> None:
        p = f"{where}." if where else ""
        require(len(self.runs) >= 1, f"{p}runs", list(self.runs), "at least one run directory")
        require(len(set(self.runs)) == len(self.runs), f"{p}runs", list(self.runs), "distinct")
        require(
            not self.labels or len(self.labels) == len(self.runs),
            f"{p}labels",
            list(self.labels),
            f"one label per run ({len(self.runs)}), or none",
        )
        suffix = Path(self.out).suffix.lower().lstrip(".")
        require(
            suffix in _FORMATS,
            f"{p}out",
            self.out,
            f"a file name ending in one of .{', .'.join(_FORMATS)}",
        )


def plot_config(cfg: dict[str, Any]) -> PlotConfig:
    """Plain dict of plot.py's config -> PlotConfig; `runs=runs/a` may name just one run."""
    cfg = {k: v for k, v in cfg.items() if k != "hydra"}
    if cfg.get("runs") in (None, "???"):
        raise ValueError("runs is required, e.g. runs=[runs/a,runs/b]")
    for key in ("runs", "labels"):
        if isinstance(cfg.get(key), str):
            cfg[key] = [cfg[key]]
    return from_dict(PlotConfig, cfg, where="plot")


@dataclasses.dataclass(frozen=True)
class Curve:
    """One run's curve at the env steps that every one of its S seeds logged (N of them).

    steps: [N] int64 env steps per seed, increasing.
    seconds: [N] float64 wall-clock seconds since the process start (or each seed's first
      event, by the clock), mean over seeds.
    values: [S, N] float64 the metric of each seed.
    mean, low, high: [N] float64 the mean over seeds and the band's edges.
    """

    run_dir: Path
    metric: str
    steps: np.ndarray
    seconds: np.ndarray
    values: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray

    @property
    def num_seeds(self) -> int:
        return self.values.shape[0]

    def describe(self, label: str) -> str:
        """One line: the last value, the seeds, where the curve ends."""
        seeds = f"mean of {self.num_seeds} seeds" if self.num_seeds > 1 else "1 seed"
        return (
            f"{label}: {self.metric} {self.mean[-1]:.4g} ({seeds}) at "
            f"{self.steps[-1]:,} env steps, {self.seconds[-1]:.1f} s; {self.steps.size} points"
        )


def event_dirs(run_dir: Path) -> list[Path]:
    """The run's per-seed event folders, in seed order; ValueError if there are none."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"run directory {str(run_dir)!r} does not exist")
    base = run_dir / "tensorboard"
    seeds = [p for p in base.glob("seed_*") if p.name.removeprefix("seed_").isdigit()]
    seeds.sort(key=lambda p: int(p.name.removeprefix("seed_")))
    found = [d for d in (seeds or [base]) if any(d.glob("events.out.tfevents.*"))]
    if not found:
        raise ValueError(
            f"run directory {str(run_dir)!r} has no TensorBoard event files; expected "
            "tensorboard/events.out.tfevents.* or tensorboard/seed_*/events.out.tfevents.* "
            "(a train.py run directory)"
        )
    return found


def run_label(run_dir: Path) -> str:
    """The run's agent name (config.json, else summary.json; a sweep's combination folder:
    the agent and the combination), else the folder's name."""

    def from_summary(saved: dict) -> str:
        return " ".join(str(saved[k]) for k in ("agent", "name") if k in saved)

    for name, read in (("config.json", lambda c: c["agent"]["name"]), ("summary.json", None)):
        path = Path(run_dir) / name
        try:
            saved = json.loads(path.read_text())
            return str(read(saved) if read else from_summary(saved))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return Path(run_dir).resolve().name


def _load(event_dir: Path) -> event_accumulator.EventAccumulator:
    # size 0 keeps every scalar (the default keeps a reservoir sample of 10,000 per tag).
    acc = event_accumulator.EventAccumulator(
        str(event_dir), size_guidance={event_accumulator.SCALARS: 0}
    )
    acc.Reload()
    return acc


def process_start(run_dir: Path) -> float:
    """Unix time at which the run's (last) training process started, from summary.json;
    ValueError if the run has none."""
    path = Path(run_dir) / "summary.json"
    try:
        start = json.loads(path.read_text()).get("process_start")
    except (OSError, ValueError) as err:
        raise ValueError(
            f"clock=process needs {str(path)!r} (a finished train.py run): {err}; "
            "use clock=first_event"
        ) from None
    if start is None:
        raise ValueError(
            f"clock=process: {str(path)!r} has no process_start (a run from before it was "
            "recorded, or a platform without /proc); use clock=first_event"
        )
    return float(start)


def read_scalars(
    event_dir: Path, metric: str, origin: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps [n] int64, seconds since `origin` (a Unix time; None: the first event) [n],
    values [n]) of `metric` in one seed's event folder, by increasing step; a step logged
    twice (a resumed run redoing a chunk) keeps its latest value. ValueError listing the
    scalar tags if `metric` is absent."""
    acc = _load(event_dir)
    tags = sorted(acc.Tags()["scalars"])
    if metric not in tags:
        raise ValueError(
            f"metric={metric!r} is not logged in {str(event_dir)!r}; its scalar tags are: "
            f"{', '.join(tags) or '(none)'}"
        )
    latest = {e.step: e for e in sorted(acc.Scalars(metric), key=lambda e: e.wall_time)}
    events = [latest[s] for s in sorted(latest)]
    start = acc.FirstEventTimestamp() if origin is None else origin
    steps = np.array([e.step for e in events], dtype=np.int64)
    seconds = np.array([e.wall_time - start for e in events], dtype=np.float64)
    return steps, seconds, np.array([e.value for e in events], dtype=np.float64)


def _band(values: np.ndarray, spread: str) -> tuple[np.ndarray, np.ndarray]:
    """values [S, N] -> (low [N], high [N]) over seeds."""
    if spread == "std":
        mean, std = values.mean(axis=0), values.std(axis=0)
        return mean - std, mean + std
    return values.min(axis=0), values.max(axis=0)


def load_curve(
    run_dir: Path | Sequence[Path], metric: str, spread: str = "minmax", clock: str = "process"
) -> Curve:
    """`metric` of every seed of `run_dir` (or of several runs, pooled), at the steps all
    seeds logged (a seed skips a step whose value was not finite), with the mean and band
    over seeds; seconds by `clock` (CLOCKS), each run's from its own origin."""
    require(clock in CLOCKS, "clock", clock, f"one of {', '.join(CLOCKS)}")
    run_dirs = [Path(run_dir)] if isinstance(run_dir, str | Path) else [Path(r) for r in run_dir]
    per_seed = []
    for run in run_dirs:
        origin = process_start(run) if clock == "process" else None
        per_seed += [read_scalars(d, metric, origin) for d in event_dirs(run)]
    common = per_seed[0][0]
    for steps, _, _ in per_seed[1:]:
        common = np.intersect1d(common, steps)
    if common.size == 0:
        names = ", ".join(repr(str(r)) for r in run_dirs)
        raise ValueError(f"the seeds of {names} share no step with {metric!r} logged")
    rows = [np.isin(steps, common) for steps, _, _ in per_seed]
    seconds = np.stack([s[r] for (_, s, _), r in zip(per_seed, rows, strict=True)])
    values = np.stack([v[r] for (_, _, v), r in zip(per_seed, rows, strict=True)])
    low, high = _band(values, spread)
    return Curve(
        run_dirs[0], metric, common, seconds.mean(axis=0), values, values.mean(0), low, high
    )


def _labels(runs: Sequence[str], labels: Sequence[str]) -> list[str]:
    """The given labels, or agent names, with the run's path added where two coincide."""
    if labels:
        return list(labels)
    names = [run_label(Path(r)) for r in runs]
    return [f"{n} ({r})" if names.count(n) > 1 else n for n, r in zip(names, runs, strict=True)]


def draw(
    curves: dict[str, Curve],
    out: Path,
    spread: str = "minmax",
    dpi: int = 100,
    log_steps: bool = False,
    clock: str = "process",
) -> None:
    """Save the two-panel figure (vs env steps, vs wall-clock seconds) of `curves` to `out`."""
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax_steps, ax_time = fig.subplots(1, 2, sharey=True)
    metric = next(iter(curves.values())).metric
    for label, curve in curves.items():
        seeds = f"{curve.num_seeds} seed{'s' if curve.num_seeds > 1 else ''}"
        marker = "o" if curve.steps.size <= 40 else None
        for ax, x in ((ax_steps, curve.steps), (ax_time, curve.seconds)):
            (line,) = ax.plot(x, curve.mean, marker=marker, ms=3, label=f"{label} ({seeds})")
            if curve.num_seeds > 1:
                ax.fill_between(x, curve.low, curve.high, color=line.get_color(), alpha=0.2)
    band = "min to max" if spread == "minmax" else "mean ± 1 std"
    fig.suptitle(f"{metric}: mean over seeds, shaded {band}")
    ax_steps.set(xlabel="env steps (per seed)", ylabel=AXIS_LABELS.get(metric, metric))
    if clock == "process":
        ax_time.set(xlabel="wall-clock seconds since the process started (compiling included)")
    else:
        ax_time.set(xlabel="wall-clock seconds since the run's first event (after compiling)")
    for ax in (ax_steps, ax_time):
        ax.grid(alpha=0.3)
    ax_time.set_xlim(left=0)
    if log_steps:
        ax_steps.set_xscale("log")
    else:
        ax_steps.set_xlim(left=0)
    ax_steps.legend(loc="best", fontsize="small")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)


def plot_runs(config: PlotConfig) -> dict[str, Curve]:
    """Check every run, read its curves, draw them to `config.out`; label -> Curve.

    All run directories are checked for event files before any is read, and every run's
    metric is read before anything is drawn; bad input raises ValueError.
    """
    check(config, "plot")
    for run in config.runs:
        event_dirs(Path(run))
        if config.clock == "process":
            process_start(Path(run))
    groups: dict[str, list[Path]] = {}
    for label, run in zip(_labels(config.runs, config.labels), config.runs, strict=True):
        groups.setdefault(label, []).append(Path(run))
    curves = {
        label: load_curve(runs, config.metric, config.spread, config.clock)
        for label, runs in groups.items()
    }
    draw(curves, Path(config.out), config.spread, config.dpi, config.log_steps, config.clock)
    return curves
