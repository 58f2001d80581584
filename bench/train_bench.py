"""Training benchmark: time to result for APG and PPO, each with its tuned defaults, run
exactly as a user runs them (`python train.py ...`, one process per run), cold (an empty
cache_dir) and warm (the cache the cold run left, with numbers changed as a researcher's
next run changes them: a learning rate, for APG a pole mass, and the seed; `WARM`),
against PureJaxRL's own PPO.

Reports per job, medians over `--seeds` (one cold and one warm process per seed): the
whole process's wall-clock time cold and warm; start-up (the process's time outside the
trainer's `train`: imports, composing the config, writing it); compile time (lowering
included) per program, cold and warm; training and evaluation time; and the wall-clock
time (from the start of `train`, compile included) and env steps at the first evaluation
that meets the task's solved bar (balance: 99% of 1,024 evaluation episodes last 500
steps; cartpole_v1: mean evaluation return >= 475), and for balance the trained policy's
quadratic cost as a ratio to LQR's on the same starts.

PureJaxRL runs side by side when its checkout is given (`--purejaxrl MIRROR`, a git
repository of luchris429/purejaxrl; `../shared/anchors/purejaxrl/run_pjrl.py` runs its
unmodified `ppo.py` on gymnax's CartPole-v1, gymnax from the `bench` extra), interleaved
with rlcart's PPO on cartpole_v1, one round per seed; otherwise the figures of the last
report that ran it side by side are quoted, marked as not re-run.

    python bench/train_bench.py [--seeds 0 1 2] [--purejaxrl PATH]
    python bench/train_bench.py --runs --figure docs/media/balance_apg_vs_ppo.png

`--figure` also trains APG and PPO on balance with the same settings, three seeds each
(vmapped in one process, `num_seeds=3`) and without stopping at the solved threshold, and
draws their evaluation curves with plot.py's library (agents/training/plotting.py).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine_info import machine, write_report

from agents.training.plotting import PlotConfig, plot_runs
from agents.training.saved_run import evaluate_run

ROOT = Path(__file__).resolve().parents[1]
RUN_PJRL = ROOT.parent / "shared" / "anchors" / "purejaxrl" / "run_pjrl.py"


def last_side_by_side(report: Path) -> dict | None:
    """PureJaxRL's figures from the last report of this script that ran it side by side
    (`report`, before this run overwrites it), marked as not re-run; None without one."""
    try:
        found = json.loads(report.read_text())
    except (OSError, ValueError):
        return None
    anchor = found.get("purejaxrl") or {}
    source = anchor.get("source", "")
    if source == "run side by side":
        cpu = found.get("machine", {}).get("processor", "another run's CPU")
        source = f"not re-run: {report.name}'s side-by-side run on {cpu}"
        # Where those figures came from: the report that ran them, not this one.
        anchor = {**anchor, "provenance": found.get("provenance")}
    elif not source.startswith("not re-run:"):  # else passed on as the last run quoted it
        return None
    figures = {k: anchor[k] for k in ("compile_s", "run_s", "total_s")}
    return {"source": source, "provenance": anchor.get("provenance"), **figures}


RUNS = {
    "apg_balance": ["agent=apg", "env=balance", "num_envs=4096"],
    # The same on every device (on a CPU: one per core), the env batch split across them.
    "apg_balance_all_devices": ["agent=apg", "env=balance", "num_envs=4096", "devices=all"],
    "ppo_balance": ["agent=ppo", "env=balance"],
    "ppo_cartpole_v1": ["agent=ppo", "env=cartpole_v1"],
}
# What the warm process changes, as a researcher's next run does: numbers only (data, so
# every program comes from the cache), and the seed (+ WARM_SEED).
WARM = {
    "apg_balance": ["agent.learning_rate=0.011", "env.overrides.pole_mass=0.11"],
    "apg_balance_all_devices": ["agent.learning_rate=0.011", "env.overrides.pole_mass=0.11"],
    "ppo_balance": ["agent.learning_rate=3e-4"],
    "ppo_cartpole_v1": ["agent.learning_rate=3e-4"],
}
WARM_SEED = 100


def _train_py(run_dir: Path, *overrides: str) -> float:
    """`python train.py overrides... progress=false run_dir=...`, as a user runs it; the
    process's wall-clock seconds."""
    cmd = [sys.executable, str(ROOT / "train.py"), *overrides, "progress=false"]
    start = time.perf_counter()
    subprocess.run(
        [*cmd, f"run_dir={run_dir}"], check=True, capture_output=True, text=True, cwd=ROOT
    )
    return time.perf_counter() - start


def _process(run_dir: Path, overrides: list[str], cache: Path) -> dict:
    process_s = _train_py(run_dir, *overrides, f"cache_dir={cache}")
    summary = json.loads((run_dir / "summary.json").read_text())
    solved = summary["solved"] or {}
    programs = summary["programs"]
    return {
        "process_s": process_s,
        "startup_s": process_s - summary["wall_s"],
        "compile_s": summary["compile_s"],
        "programs": {k: v["lower_s"] + v["compile_s"] for k, v in programs.items()},
        "cache": sorted({v["cache"] for v in programs.values()}),
        "store": sorted({v.get("store", "off") for v in programs.values()}),
        "train_s": summary["train_s"],
        "eval_s": summary["eval_s"],
        "env_steps_per_s": summary["env_steps_per_s"],
        "solved_s": solved.get("wall_s"),
        "solved_env_steps": solved.get("env_steps"),
        "final_eval": summary["final_eval"],
    }


def run_once(overrides: list[str], seed: int, warm_changes: list[str]) -> dict:
    """One seed's cold process (an empty cache) and warm process (the cache it left, with
    `warm_changes` and the seed + WARM_SEED)."""
    with tempfile.TemporaryDirectory() as tmp:
        cache, args = Path(tmp) / "cache", [*overrides, f"seed={seed}"]
        cold = _process(Path(tmp) / "cold", args, cache)
        changed = [*overrides, *warm_changes, f"seed={seed + WARM_SEED}"]
        warm = _process(Path(tmp) / "warm", changed, cache)
        lqr = {}
        if "env=balance" in overrides:  # the quadratic cost of the policy against LQR's
            lqr = evaluate_run(Path(tmp) / "cold", cache_dir=str(cache))
    ratio = lqr.get("cost_ratio_to_lqr")
    return {
        "seed": seed,
        "warm_changes": [*warm_changes, f"seed={seed + WARM_SEED}"],
        "cold": cold,
        "warm": warm,
        "cost_ratio_to_lqr": ratio,
    }


def purejaxrl_once(mirror: Path, seed: int, python: str | None = None) -> dict:
    """PureJaxRL's default ppo.py on gymnax CartPole-v1 (its own process, cold), in the
    anchors' environment (`python`, which holds gymnax; default: this interpreter)."""
    cmd = [python or sys.executable, str(RUN_PJRL), str(mirror), "gymnax", str(seed)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    row = json.loads(out.stdout.strip().splitlines()[-1])
    return {**row, "seed": seed, "total_s": row["compile_s"] + row["run_s"]}


def _median(values):
    values = list(values)
    return statistics.median(values) if values and None not in values else None


def summarise(rows: list[dict]) -> dict:
    """Medians over seeds of every figure the table shows."""
    out = {"solved_all": all(r["cold"]["solved_s"] is not None for r in rows)}
    for phase in ("cold", "warm"):
        for key in ("process_s", "startup_s", "compile_s", "train_s", "eval_s", "solved_s"):
            out[f"{phase}_{key}"] = _median(r[phase][key] for r in rows)
        for program in rows[0][phase]["programs"]:
            times = (r[phase]["programs"][program] for r in rows)
            out[f"{phase}_compile_{program}_s"] = _median(times)
    out["solved_env_steps"] = _median(r["cold"]["solved_env_steps"] for r in rows)
    out["warm_solved_env_steps"] = _median(r["warm"]["solved_env_steps"] for r in rows)
    out["warm_all_from_store"] = all(r["warm"]["store"] == ["hit"] for r in rows)
    out["env_steps_per_s"] = _median(r["cold"]["env_steps_per_s"] for r in rows)
    out["cost_ratio_to_lqr"] = _median(r["cost_ratio_to_lqr"] for r in rows)
    if out["cold_solved_s"]:
        out["cold_compile_share_of_solved"] = out["cold_compile_s"] / out["cold_solved_s"]
    out["warm_over_cold_process"] = out["warm_process_s"] / out["cold_process_s"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--runs", nargs="*", default=list(RUNS))
    parser.add_argument("--purejaxrl", type=Path, help="a git repository of PureJaxRL")
    parser.add_argument(
        "--anchor-python", help="the anchors' environment's python (gymnax): .venv-anchors"
    )
    parser.add_argument("--out", default="bench/results/train_bench.json")
    parser.add_argument("--figure", help="also save the APG-against-PPO learning curves here")
    args = parser.parse_args()
    if args.figure:
        learning_curves(Path(args.figure))
    if not args.runs:
        return
    if args.purejaxrl is not None and not RUN_PJRL.is_file():
        parser.error(f"--purejaxrl needs PureJaxRL's runner at {RUN_PJRL}, which is missing")
    side_by_side = args.purejaxrl is not None
    results, purejaxrl = {}, []
    for name in args.runs:
        rows = []
        for seed in args.seeds:
            if name == "ppo_cartpole_v1" and side_by_side:  # interleaved, one round per seed
                purejaxrl.append(purejaxrl_once(args.purejaxrl, seed, args.anchor_python))
            rows.append(run_once(RUNS[name], seed, WARM[name]))
            cold = rows[-1]["cold"]
            print(
                f"{name} seed {seed}: solved {cold['solved_s']} s cold, process "
                f"{cold['process_s']:.1f} s cold / {rows[-1]['warm']['process_s']:.1f} s warm",
                flush=True,
            )
        results[name] = {
            "command": "python train.py " + " ".join(RUNS[name]),
            "runs": rows,
            **summarise(rows),
        }
    anchor = (
        {
            "runs": purejaxrl,
            "source": "run side by side",
            **{k: _median(r[k] for r in purejaxrl) for k in ("compile_s", "run_s", "total_s")},
        }
        if purejaxrl
        else last_side_by_side(Path(args.out))
    )
    ratios = _ratios(results, anchor)
    _print_table(results, anchor, ratios, len(args.seeds))
    report = {"machine": machine(), "results": results, "purejaxrl": anchor, "ratios": ratios}
    write_report(Path(args.out), report)


def learning_curves(out: Path) -> None:
    """APG and PPO on balance, 3 seeds each, the full budget; their curves to `out`."""
    with tempfile.TemporaryDirectory() as tmp:
        dirs = []
        for name in ("apg_balance", "ppo_balance"):
            run_dir = Path(tmp) / name
            _train_py(run_dir, *RUNS[name], "num_seeds=3", "stop_when_solved=false")
            dirs.append(str(run_dir))
        config = PlotConfig(tuple(dirs), str(out), labels=("APG", "PPO"), log_steps=True)
        for label, curve in plot_runs(config).items():
            print(f"{label}: eval return {curve.mean[-1]:.1f} at {curve.steps[-1]:,} steps")
    print(f"wrote {out}")


def _fmt(value, spec):
    return format(value, spec) if value is not None else "-"


def _print_table(results, anchor, ratios, seeds):
    print(f"\nmedians over {seeds} seeds; 'solved' is from the start of train(), compile included")
    head = (
        "job",
        "solved cold",
        "steps",
        "solved warm",
        "steps",
        "process cold",
        "warm",
        "startup",
        "compile cold",
        "init/chunk/eval",
        "compile warm",
        "train",
        "eval",
        "cost/LQR",
    )
    print(" | ".join(head))
    for name, r in results.items():
        programs = "/".join(
            _fmt(r.get(f"cold_compile_{p}_s"), ".1f") for p in ("init", "chunk", "evaluate")
        )
        cells = (
            name,
            _fmt(r["cold_solved_s"], ".1f"),
            _fmt(r["solved_env_steps"], ",.0f"),
            _fmt(r["warm_solved_s"], ".1f"),
            _fmt(r["warm_solved_env_steps"], ",.0f"),
            _fmt(r["cold_process_s"], ".1f"),
            _fmt(r["warm_process_s"], ".1f"),
            _fmt(r["cold_startup_s"], ".1f"),
            _fmt(r["cold_compile_s"], ".1f"),
            programs,
            _fmt(r["warm_compile_s"], ".1f"),
            _fmt(r["cold_train_s"], ".1f"),
            _fmt(r["cold_eval_s"], ".2f"),
            _fmt(r["cost_ratio_to_lqr"], ".1f"),
        )
        print(" | ".join(cells))
    if anchor:
        print(
            f"PureJaxRL PPO, gymnax CartPole-v1 ({anchor['source']}): compile "
            f"{anchor['compile_s']:.1f} s + run {anchor['run_s']:.1f} s = "
            f"{anchor['total_s']:.1f} s"
        )
    for key, value in ratios.items():
        print(f"{key}: {value:.2f}")


def _ratios(results, anchor):
    out = {}
    apg, ppo = results.get("apg_balance"), results.get("ppo_balance")
    if apg and ppo and apg["cold_solved_s"] and ppo["cold_solved_s"]:
        out["balance, cold: PPO time / APG time to solved"] = (
            ppo["cold_solved_s"] / apg["cold_solved_s"]
        )
        out["balance: PPO env steps / APG env steps to solved"] = (
            ppo["solved_env_steps"] / apg["solved_env_steps"]
        )
    cartpole = results.get("ppo_cartpole_v1")
    for phase in ("cold", "warm"):
        if anchor and cartpole and cartpole[f"{phase}_solved_s"]:
            out[f"cartpole_v1, {phase}: rlcart PPO time to 475 / PureJaxRL compile + run"] = (
                cartpole[f"{phase}_solved_s"] / anchor["total_s"]
            )
    for name, r in results.items():
        out[f"{name}: warm process / cold process"] = r["warm_over_cold_process"]
    return out


if __name__ == "__main__":
    main()
