"""plot.py and agents/training/plotting.py on the event files of real (tiny) training runs: the
image, the curves read back against what the trainer wrote, and bad input."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import seeding
from PIL import Image
from tensorboardX import SummaryWriter

from agents.training.cli import compose_config
from agents.training.plotting import FIGSIZE, PlotConfig, load_curve, plot_config, plot_runs
from agents.training.trainer import run

ROOT = Path(__file__).resolve().parents[1]

# APG: 16 envs x 10-step windows = 160 env steps per update, 12 updates in 6 chunks of 2,
# evaluated after each chunk; two seeds (tensorboard/seed_k/). PPO: 8 envs x 16 steps =
# 128 per update, 6 updates in 3 chunks; one seed (tensorboard/ itself).
APG = dict(
    overrides=("agent=apg", "agent.horizon=10", "num_envs=16", "total_steps=1_920", "num_seeds=2"),
    steps_per_chunk=320,
    chunks=6,
    seeds=2,
)
PPO = dict(
    overrides=("agent=ppo", "agent.num_steps=16", "num_envs=8", "total_steps=768", "num_seeds=1"),
    steps_per_chunk=256,
    chunks=3,
    seeds=1,
)
COMMON = ("env=balance", "log_every=2", "eval_envs=16", "checkpoint_every=0")


def _train(run_dir: Path, overrides: tuple[str, ...]) -> dict:
    cfg = compose_config(
        ROOT / "configs",
        "progress=false",
        "stop_when_solved=false",
        seeding.seed_arg(),
        *COMMON,
        *overrides,
    )
    return run(cfg, run_dir)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{"apg": (run_dir, summary, spec), "ppo": ...}: two real runs, trained once."""
    found = {}
    for name, spec in (("apg", APG), ("ppo", PPO)):
        run_dir = tmp_path_factory.mktemp(name)
        found[name] = (run_dir, _train(run_dir, spec["overrides"]), spec)
    return found


@pytest.fixture(scope="module")
def plotted(runs, tmp_path_factory):
    """(image path, curves) of both runs overlaid with default labels."""
    out = tmp_path_factory.mktemp("plot") / "curves.png"
    dirs = [str(runs[n][0]) for n in ("apg", "ppo")]
    return out, plot_runs(PlotConfig(runs=tuple(dirs), out=str(out)))


def test_image_is_a_png_of_the_figure_size(plotted):
    out, _ = plotted
    with Image.open(out) as image:
        image.verify()
    with Image.open(out) as image:
        assert image.format == "PNG"
        assert image.size == (int(FIGSIZE[0] * 100), int(FIGSIZE[1] * 100))


def test_svg_output_has_labelled_axes_with_units(runs, tmp_path):
    import matplotlib

    out = tmp_path / "curves.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text kept as text, to read
        plot_runs(PlotConfig(runs=(str(runs["apg"][0]),), out=str(out), dpi=20))
    text = out.read_text()
    assert text.startswith("<?xml") and "evaluation return (mean over episodes)" in text
    assert "env steps (per seed)" in text and "compiling included" in text


def test_curves_match_the_event_files(plotted, runs):
    """Eval points at the end of every chunk, one row per seed, and the last point equal to
    the final evaluation that summary.json records (written by the trainer, not read back
    from the event files)."""
    _, curves = plotted
    assert list(curves) == ["apg", "ppo"]  # labelled by config.json's agent name
    for name, curve in curves.items():
        _, summary, spec = runs[name]
        chunks = np.arange(1, spec["chunks"] + 1)
        np.testing.assert_array_equal(curve.steps, spec["steps_per_chunk"] * chunks)
        assert curve.steps[-1] == summary["env_steps"]
        assert curve.num_seeds == spec["seeds"] == summary["num_seeds"]
        assert curve.values.shape == (spec["seeds"], spec["chunks"])
        final = summary["final_eval"]["return_mean"]
        np.testing.assert_allclose(curve.values[:, -1], final, rtol=1e-6)
        # The default clock starts at the process's start: the first evaluation comes after
        # the start-up and the compile, the last before the summary was written.
        assert np.all(np.diff(curve.seconds) >= 0)
        assert summary["startup_s"] + summary["compile_s"] < curve.seconds[0]
        assert curve.seconds[-1] < summary["process_s"]
        np.testing.assert_allclose(curve.mean, curve.values.mean(axis=0))
        np.testing.assert_array_equal(curve.low, curve.values.min(axis=0))
        np.testing.assert_array_equal(curve.high, curve.values.max(axis=0))
    assert np.any(curves["apg"].high > curves["apg"].low)  # two seeds that differ: a band


def test_first_event_clock(runs):
    """clock=first_event: seconds from the writer's opening, within the run's train() time."""
    run_dir, summary, _ = runs["ppo"]
    curve = load_curve(run_dir, "eval/return_mean", clock="first_event")
    assert 0 <= curve.seconds[0] and curve.seconds[-1] < summary["wall_s"]
    # The two clocks differ by when the writer opened: after the start-up and the compile.
    offset = load_curve(run_dir, "eval/return_mean").seconds - curve.seconds
    np.testing.assert_allclose(offset, offset[0], atol=1e-3)
    assert summary["startup_s"] + summary["compile_s"] <= offset[0] + 0.05


def test_other_metric_and_std_band(runs):
    """loss/total is logged after every update (twice per chunk); std: mean +- std."""
    run_dir, _, spec = runs["apg"]
    curve = load_curve(run_dir, "loss/total", spread="std")
    updates = np.arange(1, 2 * spec["chunks"] + 1)
    np.testing.assert_array_equal(curve.steps, spec["steps_per_chunk"] // 2 * updates)
    std = curve.values.std(axis=0)
    np.testing.assert_allclose(curve.low, curve.mean - std)
    np.testing.assert_allclose(curve.high, curve.mean + std)


def test_labels_given_or_made_distinct(runs, tmp_path):
    apg_dir = str(runs["apg"][0])
    given = plot_runs(
        PlotConfig(
            runs=(apg_dir, str(runs["ppo"][0])),
            out=str(tmp_path / "a.png"),
            labels=("APG", "PPO"),
            dpi=20,  # small images: only the labels are checked here
        )
    )
    assert list(given) == ["APG", "PPO"]
    twin = tmp_path / "twin"  # a second "apg" run: a copy of the first
    shutil.copytree(apg_dir, twin)
    both = plot_runs(PlotConfig(runs=(apg_dir, str(twin)), out=str(tmp_path / "b.png"), dpi=20))
    assert list(both) == [f"apg ({apg_dir})", f"apg ({twin})"]
    # The same label twice: one line whose seeds are both runs' (2 + 2), pooled.
    pooled = plot_runs(
        PlotConfig(runs=(apg_dir, str(twin)), out=str(tmp_path / "c.png"), labels=("A", "A"))
    )
    assert list(pooled) == ["A"] and pooled["A"].num_seeds == 4
    np.testing.assert_array_equal(pooled["A"].values[2:], pooled["A"].values[:2])


def test_a_resumed_step_keeps_its_latest_value(tmp_path):
    """A resumed run rewrites the chunks after its checkpoint: the later value wins."""
    writer = SummaryWriter(str(tmp_path / "tensorboard"))
    for step, value in ((10, 1.0), (20, 2.0), (30, 3.0), (20, 5.0), (30, 6.0), (40, 7.0)):
        writer.add_scalar("eval/return_mean", value, step)
    writer.close()
    with pytest.raises(ValueError, match=r"clock=process needs .*summary.json"):
        load_curve(tmp_path, "eval/return_mean")
    curve = load_curve(tmp_path, "eval/return_mean", clock="first_event")
    np.testing.assert_array_equal(curve.steps, [10, 20, 30, 40])
    np.testing.assert_array_equal(curve.values, [[1.0, 5.0, 6.0, 7.0]])


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(runs=("{tmp}/nowhere",)), r"run directory '.*nowhere' does not exist"),
        (dict(runs=("{tmp}",)), r"has no TensorBoard event files; expected tensorboard/"),
        (
            dict(metric="eval/retrun_mean"),
            r"metric='eval/retrun_mean' is not logged in .*; its scalar tags are: .*"
            r"eval/return_mean, eval/return_std",
        ),
        (dict(labels=("APG",)), r"labels=\['APG'\] is invalid; expected one label per run \(2\)"),
        (dict(spread="iqr"), r"spread='iqr' is invalid; expected one of minmax, std"),
        (dict(clock="wall"), r"clock='wall' is invalid; expected one of process, first_event"),
        (dict(out="{tmp}/curves.pgn"), r"out='.*curves.pgn' is invalid; expected a file name"),
        (dict(runs=()), r"runs=\[\] is invalid; expected at least one run directory"),
    ],
)
def test_bad_input_raises_before_drawing(runs, tmp_path, change, message):
    config = dict(runs=(str(runs["apg"][0]), str(runs["ppo"][0])), out=str(tmp_path / "c.png"))
    config.update(
        {k: v.format(tmp=tmp_path) if isinstance(v, str) else v for k, v in change.items()}
    )
    config["runs"] = tuple(r.format(tmp=tmp_path) for r in config["runs"])
    with pytest.raises(ValueError, match=message):
        plot_runs(PlotConfig(**config))
    assert not (tmp_path / "c.png").exists()


def test_plot_config_needs_runs_and_takes_one_as_text():
    with pytest.raises(ValueError, match=r"runs is required"):
        plot_config({"runs": "???", "out": "c.png"})
    assert plot_config({"runs": "runs/a", "labels": "A"}).runs == ("runs/a",)
    with pytest.raises(ValueError, match=r"unknown key plot.lables"):
        plot_config({"runs": ["runs/a"], "lables": ["A"]})


def test_plot_py_writes_the_image_and_nothing_else(runs, tmp_path, run_script):
    dirs = ",".join(str(runs[n][0]) for n in ("apg", "ppo"))
    result = run_script(
        "plot.py", f"runs=[{dirs}]", "out=curves.png", "labels=[APG,PPO]", cwd=tmp_path
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "APG: eval/return_mean" in result.stdout and "6 points" in result.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.png"]  # no .hydra/, no log


def test_plot_py_bad_input_exits_2(runs, tmp_path, run_script):
    result = run_script("plot.py", f"runs=[{runs['apg'][0]}]", "metric=bogus", cwd=tmp_path)
    assert result.returncode == 2
    assert "error: metric='bogus' is not logged" in result.stderr
    assert "eval/return_mean" in result.stderr  # lists what is there
    assert not any(tmp_path.iterdir())
