"""Training end to end through train.py's config path (Hydra's compose API, via
agents.training.cli): learning, seeds, resume, compiles, TensorBoard events, bad input."""

import json
import math
import re
import shutil
from pathlib import Path

import jax
import numpy as np
import pytest
import seeding

from agents.base import get_agent
from agents.training import run_directory
from agents.training.cli import compose_config
from agents.training.config import parse_config
from agents.training.saved_run import evaluate_run
from agents.training.trainer import Trainer, run

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def _cfg(*overrides: str) -> dict:
    return compose_config(CONFIGS, "progress=false", seeding.seed_arg(), *overrides)


APG_SMALL = (
    "agent=apg",
    "env=balance",
    "num_envs=256",
    "agent.horizon=100",
    "total_steps=1_024_000",
    "log_every=10",
    "eval_envs=256",
    "checkpoint_every=1",
    "stop_when_solved=false",
)
# Two APG updates on 32 envs: runs compared member by member (vmapped seeds, sweeps).
# Without observation normalisation: its running statistics' last bit depends on the batch
# layout (one member of a vmap or a run alone), and a random-init policy's 20-step gradient
# amplifies it; with it, the members of 16 seeds' pairs differed from their runs alone by up
# to 0.024 in a parameter (a whole Adam step) and 0.5% in return, without it by at most
# 6e-8 and 1e-7 (measured on an AMD EPYC).
APG_TINY = (
    "agent=apg",
    "num_envs=32",
    "agent.horizon=20",
    "total_steps=1_280",
    "log_every=2",
    "eval_envs=16",
    "stop_when_solved=false",
    "agent.normalize_obs=false",
)
PPO_SMALL = (
    "agent=ppo",
    "env=cartpole_v1",
    "num_envs=8",
    "agent.num_steps=64",
    "total_steps=61_440",
    "log_every=30",
    "eval_envs=128",
    "eval_every=4",
)


@pytest.fixture(scope="module")
def apg_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("apg")
    return run_dir, run(_cfg(*APG_SMALL), run_dir)


def _final_params(run_dir: Path):
    newest = run_directory.latest_checkpoint(run_dir / "checkpoints")
    return jax.tree.leaves(run_directory.checkpoint_state(newest)["params"])


def test_apg_learns_balance(apg_run):
    """40 APG updates on 256 envs (1 M env steps) bring the evaluation episodes to the time
    limit: over 20 seeds (vmapped) the mean length was 499.9-500 and the fraction lasting
    500 steps 0.992-1.0; the untrained policy's lasted 25-468 steps, which depends on the
    seed, so the bound is a fixed one well above a random policy's."""
    run_dir, summary = apg_run
    final = summary["final_eval"]
    assert summary["env_steps"] == 1_024_000
    assert final["length_mean"][0] > 450 and final["success"][0] > 0.5, final
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] == 1_024_000


def test_ppo_learns_cartpole(tmp_path):
    """60k env steps of PPO on CartPole-v1: an evaluation return far above a random
    policy's (about 22). Measured over 11 seeds (10 of them vmapped): 366-492, so 150 has a
    margin of more than 2x. (The untrained policy's greedy actions score 9-204 depending on
    the seed, so it is no baseline to beat by a fixed amount.)"""
    summary = run(_cfg(*PPO_SMALL), tmp_path)
    final = summary["final_eval"]["return_mean"][0]
    assert final > 150, summary["final_eval"]
    # The diagnostics PPO users read (CleanRL, SB3), as TensorBoard reads them back.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tmp_path / "tensorboard"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("train/explained_variance", "loss/clip_fraction", "train/learning_rate"):
        assert tag in tags, (tag, sorted(tags))
    # Explained variance stays small in this short run and wanders (its last value was below
    # its first for one seed of five); over 20 seeds its largest value per run was 0.12-0.34.
    explained = [e.value for e in acc.Scalars("train/explained_variance")]
    assert all(math.isfinite(v) and v <= 1 for v in explained) and max(explained) > 0.05
    # Whether any ratio leaves the clip range in these small updates depends on the seed
    # (none did for one seed of five); the policy moving does not: the k3 estimate of the
    # KL is >= 0, and > 0 once a minibatch's ratios differ from 1.
    clipped = [e.value for e in acc.Scalars("loss/clip_fraction")]
    kl = [e.value for e in acc.Scalars("loss/approx_kl")]
    assert all(0 <= c <= 1 for c in clipped) and min(kl) >= 0 and max(kl) > 0
    session, _ = _hparams_plugin(tmp_path / "tensorboard")
    assert session["agent"].string_value == "ppo" and "agent.clip_eps" in session


def test_event_files_have_the_expected_tags(apg_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir, _ = apg_run
    acc = EventAccumulator(str(run_dir / "tensorboard"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in (
        "train/episode_return",
        "train/episode_length",
        "train/grad_norm",
        "train/params_norm",
        "train/skipped_updates",
        "loss/apg_window",
        "loss/total",
        "train/learning_rate",
        "eval/success",
        "eval/return_mean",
        "perf/env_steps_per_s",
        "perf/compile_s",
    ):
        assert tag in tags, (tag, sorted(tags))
    steps = [e.step for e in acc.Scalars("loss/total")]
    assert steps[0] == 256 * 100 and steps[-1] == 1_024_000  # indexed by env steps
    rates = [e.value for e in acc.Scalars("train/learning_rate")]
    assert rates[0] == pytest.approx(1e-2, rel=1e-6)  # the configured step size ...
    assert all(b <= a for a, b in zip(rates, rates[1:], strict=False))  # ... decaying
    # One run per seed, no hparams sub-run; the session names the agent, the seed and
    # the agent's own fields, in an experiment whose columns cover every agent.
    assert not [p for p in (run_dir / "tensorboard").iterdir() if p.is_dir()]
    session, experiment = _hparams_plugin(run_dir / "tensorboard")
    assert session["agent"].string_value == "apg" and session["seed"].number_value == seeding.seed(
        0
    )
    assert session["agent.horizon"].number_value == 100 and "agent.lr_decay" in session
    assert "progress" not in session and "resume" not in session
    columns = {h.name for h in experiment.hparam_infos}
    assert {"agent.clip_eps", "agent.td_lambda", "agent.lr_decay", "seed"} <= columns
    assert "hparam/return_mean" in {m.name.tag for m in experiment.metric_infos}


def _hparams_plugin(log_dir):
    """(session start hparams, experiment) of the run in `log_dir`, read back with
    TensorBoard's own event reader and hparams plugin protos."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams import plugin_data_pb2

    acc = EventAccumulator(str(log_dir))
    acc.Reload()
    content = acc.PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(
        content["_hparams_/session_start_info"]
    ).session_start_info.hparams
    experiment = plugin_data_pb2.HParamsPluginData.FromString(
        content["_hparams_/experiment"]
    ).experiment
    return start, experiment


def test_resume_equals_uninterrupted(apg_run, tmp_path):
    """Kill after chunk 1 (keep only its checkpoint), resume: same final parameters."""
    run_dir, _ = apg_run
    resumed = tmp_path / "resumed"
    shutil.copytree(run_dir / "checkpoints", resumed / "checkpoints")
    for later in sorted((resumed / "checkpoints").glob("ckpt_*.msgpack"))[1:]:
        later.unlink()
    assert [p.name for p in (resumed / "checkpoints").glob("*.msgpack")] == [
        "ckpt_000001.msgpack"
    ]  # chunks 0..3; the last three checkpoints are kept
    summary = run(_cfg(*APG_SMALL, "resume=true"), resumed)
    assert summary["chunks_run"] == 2
    for a, b in zip(_final_params(run_dir), _final_params(resumed), strict=True):
        np.testing.assert_array_equal(a, b)


def test_resume_passes_over_a_damaged_newest_checkpoint(apg_run, tmp_path, capsys):
    """The newest checkpoint cut in half and a half-written one never renamed into place (a
    kill mid-write): resume names the damaged file, starts from the one before, and ends
    with the uninterrupted run's parameters."""
    run_dir, _ = apg_run
    resumed = tmp_path / "resumed"
    shutil.copytree(run_dir / "checkpoints", resumed / "checkpoints")
    newest = resumed / "checkpoints" / "ckpt_000003.msgpack"
    newest.write_bytes(newest.read_bytes()[:1000])
    (resumed / "checkpoints" / "ckpt_000004.tmp").write_bytes(b"partial")
    summary = run(_cfg(*APG_SMALL, "resume=true"), resumed)
    assert "ckpt_000003.msgpack' is corrupt" in capsys.readouterr().err
    assert summary["chunks_run"] == 1  # chunk 3 again, from checkpoint 2
    for a, b in zip(_final_params(run_dir), _final_params(resumed), strict=True):
        np.testing.assert_array_equal(a, b)


TINY = ("agent=apg", "num_envs=16", "agent.horizon=5", "total_steps=800", "log_every=5")


def test_a_fresh_run_into_a_used_run_dir_stops_unless_overwrite(apg_run, tmp_path):
    """A run directory belongs to one run: a fresh run there stops before writing anything
    (config.json untouched); overwrite=true deletes the old run's outputs first."""
    run_dir, _ = apg_run
    used = tmp_path / "used"
    shutil.copytree(run_dir, used)
    before = (used / "config.json").read_bytes()
    with pytest.raises(ValueError, match=r"already holds a run's checkpoints .*resume=true"):
        run(_cfg(*TINY), used)
    assert (used / "config.json").read_bytes() == before
    summary = run(_cfg(*TINY, "overwrite=true"), used)
    names = [p.name for p in run_directory.checkpoint_files(used / "checkpoints")]
    assert names == ["ckpt_000001.msgpack"] and summary["env_steps"] == 800  # 2 chunks
    assert len(list((used / "tensorboard").glob("events.out.tfevents.*"))) == 1


def test_vmapped_seeds_equal_separate_runs(tmp_path):
    seeds = (seeding.seed(5), seeding.seed(6))
    together = run(_cfg(*APG_TINY, "num_seeds=2", f"seed={seeds[0]}"), tmp_path / "both")
    alone = [run(_cfg(*APG_TINY, f"seed={s}"), tmp_path / f"s{s}") for s in seeds]
    both = _final_params(tmp_path / "both")
    for k, s in enumerate(seeds):
        single = _final_params(tmp_path / f"s{s}")
        for a, b in zip(both, single, strict=True):
            np.testing.assert_allclose(a[k], b[0], rtol=2e-5, atol=1e-6)
        np.testing.assert_allclose(
            together["final_eval"]["return_mean"][k],
            alone[k]["final_eval"]["return_mean"][0],
            rtol=1e-4,
        )
    assert (tmp_path / "both" / "tensorboard" / "seed_1").is_dir()
    for k, s in enumerate(seeds):  # each seed's run records the seed it used
        session, _ = _hparams_plugin(tmp_path / "both" / "tensorboard" / f"seed_{k}")
        assert session["seed"].number_value == s


def test_no_recompile_after_first_chunk():
    train_config, spec, agent_config = parse_config(
        _cfg("agent=apg", "num_envs=16", "agent.horizon=5", "total_steps=800", "log_every=2")
    )
    trainer = Trainer(train_config, spec, agent_config)
    chunk = trainer.chunk_fn()
    state = trainer.init_fn()(trainer.data, trainer.seed_keys())
    for _ in range(3):
        state, _ = chunk(trainer.data, state)
    assert chunk._cache_size() == 1


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ("num_envs=0",),
            r"config.num_envs=0 is invalid; expected an integer in \[1, 16,777,216\]",
        ),
        (
            (
                "agent=ppo",
                "env=cartpole_v1",
                "num_envs=6",
                "agent.num_minibatches=4",
                "agent.num_steps=3",
            ),
            r"num_minibatches=4 does not divide .* 6 \* 3 = 18",
        ),
        (("+agent.learnin_rate=1",), r"unknown key agent.learnin_rate; valid keys are:"),
        (("+bogus=1",), r"unknown key config.bogus"),
        (
            ("agent.name=sac",),
            r"unknown agent 'sac'; registered agents are: apg, gippo, ppo, sapo, shac",
        ),
        (("env.name=pendulum",), r"env.name='pendulum' is invalid; expected one of"),
        (("env.overrides.pole_mass=-1",), r"pole_mass=-1.0 is invalid"),
        (("env.overrides={pole_mass:-1}",), r"pole_mass=-1.0 is invalid"),
        (("agent.horizon=2.5",), r"agent.horizon=2.5 is invalid; expected a finite int"),
        (("agent=apg", "env=cartpole_v1"), r"agent=apg needs a continuous action"),
        (("agent=shac", "env=cartpole_v1"), r"agent=shac needs a continuous action"),
        (("agent=shac", "agent.activation=gelu"), r"agent.activation='gelu' is invalid"),
        (
            ("agent=shac", "num_envs=6", "agent.horizon=3"),
            r"num_minibatches=4 does not divide .* 6 \* 3 = 18",
        ),
        (("eval_envs=-3",), r"config.eval_envs=-3"),
        (
            ("env.train_overrides.max_steps=0",),
            r"env.train_overrides: CartPoleParams.max_steps=0 is invalid; expected an integer >= 1",
        ),
        (
            ("num_envs=100000000",),
            r"num_envs=100000000 is invalid; expected an integer in \[1, 16,777,216\]",
        ),
        (
            ("total_steps=1e20",),
            r"total_steps=100000000000000000000 is invalid; expected an integer in \[1, ",
        ),
        (("agent.learning_rate=0",), r"agent.learning_rate=0.0 is invalid; expected > 0$"),
        (("agent.lr_decay=1.5",), r"agent.lr_decay=1.5 is invalid; expected in \(0, 1\]$"),
        (("agent.hidden=[]",), r"agent.hidden=\[\] is invalid; expected a non-empty list"),
        (("agent=ppo", "agent.gamma=-0.1"), r"agent.gamma=-0.1 is invalid; expected in \[0, 1\]"),
        (("diagnose_horizons=[8,0]",), r"config.diagnose_horizons=\[8, 0\] is invalid"),
        (("cache_dir=3",), r"config.cache_dir=3 is invalid; expected a str or null"),
        (("stall_warning_s=-1",), r"config.stall_warning_s=-1.0 is invalid; expected >= 0"),
        (("stop_success=1.5",), r"config.stop_success=1.5 is invalid; expected in \[0, 1\]"),
        (("devices=0",), r"config.devices=0 is invalid; expected None, 'all' or an integer"),
        (("devices=most",), r"config.devices='most' is invalid"),
        # Sweeps (tests/test_sweep.py has the rest).
        (("sweep.agent.horizon=[10,20]",), r"sweep.agent.horizon=\[10, 20\] is invalid; .*data"),
        (("sweep.agent.clip_eps=[0.1]",), r"sweep.agent.clip_eps=\[0.1\] is invalid; .*'apg'"),
        (("sweep.agent.learning_rate=[]",), r"sweep.agent.learning_rate=\[\] is invalid"),
        (("sweep.agent.learning_rate=0.1",), r"expected a non-empty list of numbers"),
        (("sweep.agent.learning_rate=[1e-3,-1]",), r"sweep.agent.learning_rate=-1.0 is invalid"),
        (("sweep.agent.learning_rate=[1e-3,1e-3]",), r"expected distinct values"),
        (("sweep.agent.lr_decay=[0.5,2]",), r"sweep.agent.lr_decay=2.0 is invalid; .*\(0, 1\]"),
    ],
)
def test_bad_config_stops_before_compiling(overrides, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        run(_cfg(*overrides), tmp_path)
    assert not (tmp_path / "checkpoints").exists()


def test_stop_success_keeps_a_solved_run_going():
    """stop_when_solved ends a run once it is solved; with stop_success, only once every
    member's latest success is also at least that (the solved record is unchanged)."""
    from agents.training.supervision import Progress
    from agents.training.trainer import _stop_met

    config, _, _ = parse_config(_cfg("stop_when_solved=true"))
    strict, _, _ = parse_config(_cfg("stop_when_solved=true", "stop_success=0.998"))
    unsolved = Progress(start=0.0, final_eval={"success": np.array([1.0, 1.0])})
    assert not _stop_met(config, unsolved) and not _stop_met(strict, unsolved)
    for success, stops in (([0.99, 1.0], False), ([0.998, 1.0], True), ([1.0, 0.997], False)):
        progress = Progress(start=0.0, solved_at={"env_steps": 10})
        progress.final_eval = {"success": np.array(success)}
        assert _stop_met(config, progress)
        assert _stop_met(strict, progress) == stops, success
    assert not _stop_met(strict, Progress(start=0.0, solved_at={"env_steps": 10}))  # resumed


def test_train_overrides_change_the_training_envs_only(tmp_path):
    """env.train_overrides.max_steps=16 on swingup (240 steps, no termination): the
    training episodes last 16 steps, the evaluation's the task's 240; env.overrides reach
    both."""
    from agents.training.plotting import read_scalars

    args = (
        "agent=apg",
        "env=swingup",
        "num_envs=16",
        "agent.horizon=16",
        "total_steps=2048",
        "log_every=4",
        "eval_envs=8",
        "agent.learning_rate=1e-4",  # what is learnt does not matter here
        "env.train_overrides.max_steps=16",
    )
    trainer = Trainer(*parse_config(_cfg(*args, "env.overrides.pole_mass=0.2")))
    assert trainer.train_params.max_steps == 16 and trainer.env_params.max_steps == 240
    assert float(trainer.train_params.pole_mass) == 0.2 == float(trainer.env_params.pole_mass)
    summary = run(_cfg(*args), tmp_path)
    assert summary["final_eval"]["length_mean"] == [240.0]
    _, _, lengths = read_scalars(tmp_path / "tensorboard", "train/episode_length")
    # (the first episodes start at staggered clocks, as APG begins)
    assert np.all(lengths <= 16.0) and np.all(lengths[1:] == 16.0), lengths


def test_ppo_step_size_stays_at_0_past_the_planned_updates(tmp_path):
    """PPO's annealed step size reaches 0 at the planned num_updates and stays there when
    the last chunk runs past them (3 planned, 2 chunks of 2 run): it once turned negative
    there, and 29 such updates at the end of a 10 M run wiped out a solved swing-up."""
    from agents.training.plotting import read_scalars

    args = (
        "agent=ppo",
        "env=cartpole_v1",
        "num_envs=8",
        "agent.num_steps=16",
        "total_steps=384",  # 3 updates of 8 x 16
        "log_every=2",
        "eval_envs=4",
    )
    summary = run(_cfg(*args), tmp_path)
    assert summary["env_steps"] == 512  # 4 updates
    _, _, rates = read_scalars(tmp_path / "tensorboard", "train/learning_rate")
    # One per update: falling while updates are planned, then 0 (up to XLA's rounding of
    # k / n: 7e-12), where 1 - 4 / 3 gave -8.3e-5.
    assert rates.size == 4 and np.all(np.diff(rates) < 0) and rates[2] > 0, rates
    assert abs(rates[-1]) <= 1e-7 * 2.5e-4, rates


def test_agent_registry_lists_builtins():
    for name in ("apg", "ppo", "shac"):
        assert get_agent(name).name == name


def test_evaluate_py_restores_the_policy(apg_run, tmp_path):
    run_dir, summary = apg_run
    result = evaluate_run(run_dir, eval_envs=256)
    assert result["env_steps"] == summary["env_steps"]
    assert result["length_mean"][0] > 450  # the trained policy, not a fresh one
    with pytest.raises(ValueError, match=r"has no config.json"):
        evaluate_run(tmp_path)


def test_train_py_sweep_and_bad_value(tmp_path, run_script):
    """`python train.py -m ...` runs one job per value, each in its own directory; a bad
    value exits with status 2 and a message naming it, before any run directory fills."""
    tiny = (
        "num_envs=16",
        "agent.horizon=10",
        "total_steps=640",
        "log_every=2",
        "eval_envs=16",
        "progress=false",
    )
    result = run_script(
        "train.py",
        "-m",
        "agent.learning_rate=1e-3,3e-3",
        seeding.seed_arg(),
        *tiny,
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    summaries = sorted((tmp_path / "sweep").glob("*/summary.json"))
    assert len(summaries) == 2
    rates = [
        json.loads((s.parent / "config.json").read_text())["agent"]["learning_rate"]
        for s in summaries
    ]
    assert rates == [1e-3, 3e-3]
    bad = run_script("train.py", "num_envs=0", f"run_dir={tmp_path / 'bad'}", cwd=tmp_path)
    assert bad.returncode == 2
    assert "config.num_envs=0 is invalid; expected an integer in [1, 16,777,216]" in bad.stderr
    assert not (tmp_path / "bad" / "checkpoints").exists()


def test_gradient_diagnostics_logged_when_asked(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run(
        _cfg(
            "agent=apg",
            "num_envs=16",
            "agent.horizon=10",
            "total_steps=320",
            "log_every=2",
            "eval_envs=16",
            "diagnose_horizons=[4,16]",
        ),
        tmp_path,
    )
    acc = EventAccumulator(str(tmp_path / "tensorboard"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for h in (4, 16):
        for name in ("grad_norm", "snr", "jacobian_norm"):
            assert f"diagnostics/{name}_h{h}" in tags, sorted(tags)


def test_robustness_grid_rejects_unknown_fields():
    from agents.training.evaluation import robustness_grid

    trainer = Trainer(*parse_config(_cfg("agent=apg", "num_envs=16")))
    with pytest.raises(ValueError, match=r"unknown grid field 'pole_lenght'"):
        robustness_grid(trainer, None, {"pole_mass": [0.1], "pole_lenght": [1.0]}, seeding.key(0))
    with pytest.raises(ValueError, match=r"expected two fields"):
        robustness_grid(trainer, None, {"pole_mass": [0.1]}, seeding.key(0))


def test_evaluate_renders_the_trained_policy(apg_run, capsys):
    """evaluate.py render=true: one episode of the trained policy as a GIF at the env's real
    time (balance's 100 steps/s played as every 2nd state at 50 fps) and as an MP4 (every
    state at 100 fps), however long the episode drawn lasts."""
    import imageio.v3 as iio
    from PIL import Image

    run_dir, _ = apg_run
    result = evaluate_run(run_dir, eval_envs=64, render=True)
    length = int(re.search(r"\((\d+) steps\)", capsys.readouterr().out).group(1))
    assert 0 < length <= 500
    gif = Path(result["videos"][0])
    assert gif.name == f"balance_seed{seeding.seed(0)}.gif"
    with Image.open(gif) as image:
        frames = image.n_frames  # the start + each step, every 2nd
        durations = []
        for k in range(frames):
            image.seek(k)
            durations.append(image.info["duration"])
    assert frames == length // 2 + 1 and durations == [20] * frames, (length, frames)
    result = evaluate_run(run_dir, eval_envs=64, render=True, video_format="mp4")
    mp4 = Path(result["videos"][0])
    assert iio.imread(mp4, plugin="FFMPEG").shape == (length + 1, 320, 480, 3)
    assert iio.immeta(mp4, plugin="FFMPEG")["fps"] == pytest.approx(100)
    with pytest.raises(ValueError, match=r"video_format='avi' is invalid; expected one of"):
        evaluate_run(run_dir, render=True, video_format="avi")


@pytest.mark.parametrize("encoder", ["moviepy", "none"])
def test_rollout_video_logged_every_video_every_evaluations(tmp_path, monkeypatch, encoder):
    """eval/rollout is a video (an animated GIF, at the env's real time, no more than
    TENSORBOARD_MAX_FPS) of the recorded episode; where none can be encoded, a 2 x 3 grid
    of frames. Either way a GIF of it goes to videos/."""
    import io

    from PIL import Image
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from agents.training import reporting

    if encoder == "none":
        monkeypatch.setattr(reporting, "tensorboard_video_possible", lambda: False)
    else:
        assert reporting.tensorboard_video_possible()  # moviepy is a dependency
    run(
        _cfg(
            "agent=apg",
            "num_envs=16",
            "agent.horizon=10",
            "total_steps=640",
            "log_every=1",
            "eval_envs=16",
            "eval_every=1",
            "video_every=2",
        ),
        tmp_path,
    )
    acc = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"images": 0})
    acc.Reload()
    logged = acc.Images("eval/rollout")
    assert [s.step for s in logged] == [320, 640]  # 4 evaluations, every 2nd one
    gifs = sorted((tmp_path / "videos").glob("*.gif"))
    assert [p.name for p in gifs] == ["step_000000000320.gif", "step_000000000640.gif"]
    picture = Image.open(io.BytesIO(logged[-1].encoded_image_string))
    if encoder == "none":
        assert picture.format == "PNG" and picture.size == (3 * 480, 2 * 320)  # 2 x 3 frames
        return
    assert picture.format == "GIF" and picture.size == (480, 320)
    # balance steps at 100 Hz: the run directory's GIF keeps every 2nd state (50 fps, 20 ms
    # a frame), TensorBoard's every 4th (25 fps, 40 ms). Pillow merges identical
    # consecutive frames into one with their summed delay, so what a user sees is checked,
    # not how many frames the file holds: both play the same episode at its real time.
    saved, shown = _gif_timing(gifs[-1]), _gif_timing(io.BytesIO(logged[-1].encoded_image_string))
    assert all(ms % 20 == 0 for ms in saved["durations"]), saved["durations"]
    assert all(ms % 40 == 0 for ms in shown["durations"]), shown["durations"]
    # The saved GIF shows states 0, 2, ..., 2(n - 1) for 20 ms each, TensorBoard's every
    # other one of those for 40 ms: the same duration, or 20 ms longer (n odd); but
    # tensorboardX's encoder (moviepy) drops the last frame of some clips (of 11 to 14
    # frames at 25 fps, measured), so TensorBoard's may also end one frame early.
    gap = sum(shown["durations"]) - sum(saved["durations"])
    assert -40 <= gap <= 20, (saved, shown)
    assert sum(saved["durations"]) >= 60  # the episode lasts at least 3 frames
    assert saved["moves"] and shown["moves"]


def _gif_timing(file) -> dict:
    """An animated GIF's frame delays (ms) and whether its first and last frames differ."""
    from PIL import Image

    with Image.open(file) as image:
        durations, first = [], np.asarray(image.convert("RGB"))
        for k in range(image.n_frames):
            image.seek(k)
            durations.append(image.info["duration"])
        last = np.asarray(image.convert("RGB"))
    return {"durations": durations, "moves": bool(np.any(first != last))}


def test_train_py_imports_only_what_the_run_uses(tmp_path):
    """An APG run with no videos imports no distrax, PIL, imageio, matplotlib, TensorBoard
    reader or Gymnasium: they are imported where a run asks for them."""
    import subprocess
    import sys

    script = (
        "import runpy, sys\n"
        f"sys.argv = ['train.py', 'num_envs=16', 'agent.horizon=10', 'total_steps=320',\n"
        f"            'log_every=2', 'eval_envs=16', 'progress=false', 'cache_dir=null',\n"
        f"            {seeding.seed_arg()!r},\n"
        f"            'run_dir={tmp_path / 'run'}']\n"
        f"runpy.run_path({str(CONFIGS.parent / 'train.py')!r}, run_name='__main__')\n"
        "heavy = ('distrax', 'PIL', 'imageio', 'matplotlib', 'tensorboard', 'gymnasium')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().splitlines()[-1] == "[]", result.stdout[-2000:]


def test_x64_trains_in_float64(tmp_path):
    """x64=true: the env, the policy and the optimiser's moments are float64 from the first
    state on; training in a process whose x64 mode is not the config's is refused before
    anything is written, naming the key and how to set the mode."""
    args = ("agent=shac", "env=swingup", "num_envs=8", "agent.horizon=4", "total_steps=64")
    with jax.enable_x64(True):
        trainer = Trainer(*parse_config(_cfg(*args, "x64=true")))
        state = trainer.init_fn()(trainer.data, trainer.seed_keys())
        floats = {
            jax.tree_util.keystr(path): leaf.dtype
            for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]
            if jax.numpy.issubdtype(leaf.dtype, jax.numpy.floating)
        }
    assert any(".actor" in p for p in floats) and any("env_state" in p for p in floats)
    assert set(floats.values()) == {np.dtype("float64")}, floats
    refused = r"config.x64=True is invalid; expected false, .*start_runtime"
    with pytest.raises(ValueError, match=refused):
        run(_cfg(*args, "x64=true"), tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
