"""Hyperparameter sweeps in one program (`sweep.agent.<field>=[...]`): every combination of
the swept values times every seed trains in one jitted program; each member equals the run
it stands for, logs its own TensorBoard run with its own hparams, and each combination has
its summary.json, the best one named."""

import dataclasses
import json

import numpy as np
import pytest
import seeding
from test_training import APG_TINY, _cfg, _final_params, _hparams_plugin

import agents.base
from agents.algorithms.apg import APGConfig, make_apg
from agents.base import register_agent
from agents.hparams import hp
from agents.training.trainer import run

RATES = (3e-3, 3e-2)
SEEDS = (seeding.seed(5), seeding.seed(6))  # seed=SEEDS[0] num_seeds=2


@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("sweep")
    rates = ",".join(str(r) for r in RATES)
    overrides = (
        *APG_TINY,
        f"sweep.agent.learning_rate=[{rates}]",
        "num_seeds=2",
        f"seed={SEEDS[0]}",
    )
    return run_dir, run(_cfg(*overrides), run_dir)


@pytest.mark.parametrize("member", [0, 3])
def test_each_member_equals_its_own_run(sweep_run, member, tmp_path):
    """Member m trains learning rate RATES[m // 2] with seed SEEDS[m % 2], exactly as a run
    of that learning rate and seed alone does."""
    run_dir, summary = sweep_run
    rate, seed = RATES[member // 2], SEEDS[member % 2]
    alone = run(_cfg(*APG_TINY, f"agent.learning_rate={rate}", f"seed={seed}"), tmp_path)
    for a, b in zip(_final_params(run_dir), _final_params(tmp_path), strict=True):
        np.testing.assert_allclose(a[member], b[0], rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(
        summary["final_eval"]["return_mean"][member],
        alone["final_eval"]["return_mean"][0],
        rtol=1e-4,
    )
    # The learning rates really differ: the two combinations' policies are not the same.
    first, other = _final_params(run_dir)[0][0], _final_params(run_dir)[0][2]
    assert np.abs(first - other).max() > 1e-3


def test_each_member_logs_its_own_run_and_summary(sweep_run):
    run_dir, summary = sweep_run
    assert summary["num_members"] == 4 and summary["num_seeds"] == 2
    assert not (run_dir / "tensorboard").exists()
    names = [f"learning_rate={r:g}" for r in RATES]
    combos = summary["sweep"]["combinations"]
    assert [c["name"] for c in combos] == names
    for c, (name, rate) in enumerate(zip(names, RATES, strict=True)):
        folder = run_dir / "sweep" / name
        own = json.loads((folder / "summary.json").read_text())
        assert own["values"] == {"learning_rate": rate} and own["seeds"] == list(SEEDS)
        returns = summary["final_eval"]["return_mean"][2 * c : 2 * c + 2]
        assert own["final_eval"]["return_mean"] == returns
        assert own["return_mean"] == pytest.approx(np.mean(returns))
        for k, seed in enumerate(SEEDS):
            session, experiment = _hparams_plugin(folder / "tensorboard" / f"seed_{k}")
            assert session["agent"].string_value == "apg"
            assert session["seed"].number_value == seed
            assert session["agent.learning_rate"].number_value == pytest.approx(rate)
            assert session["agent.horizon"].number_value == 20
            columns = {h.name for h in experiment.hparam_infos}
            assert {"agent.learning_rate", "agent.clip_eps", "seed"} <= columns
    best = max(combos, key=lambda c: c["return_mean"])
    assert summary["sweep"]["best"] == best["name"]


def test_plot_reads_a_combination_as_a_run(sweep_run, tmp_path):
    from agents.training.plotting import load_curve, run_label

    run_dir, _ = sweep_run
    folder = run_dir / "sweep" / f"learning_rate={RATES[1]:g}"
    assert run_label(folder) == f"apg learning_rate={RATES[1]:g}"
    curve = load_curve(folder, "eval/return_mean")
    assert curve.num_seeds == 2


def test_unknown_sweep_group_is_named(tmp_path):
    cfg = _cfg(*APG_TINY)
    cfg["sweep"]["env"] = {"dt": [0.01]}
    with pytest.raises(ValueError, match=r"unknown key sweep.env; valid keys are: agent"):
        run(cfg, tmp_path)


@pytest.fixture
def branching_agents():
    """Two agents reading a float field in Python to choose what to build: APG with an
    extra `switch`, declared data in one and `hp(..., static=True)` in the other."""

    @dataclasses.dataclass(frozen=True)
    class DataSwitch(APGConfig):
        switch: float = hp(0.0)

    @dataclasses.dataclass(frozen=True)
    class StaticSwitch(APGConfig):
        switch: float = hp(0.0, static=True)

    def factory(config, venv, env_params, total_steps):
        if config.switch > 0:  # a Python decision: needs a concrete value
            config = dataclasses.replace(config, horizon=config.horizon + 1)
        return make_apg(config, venv, env_params, total_steps)

    register_agent("data_switch", DataSwitch)(factory)
    register_agent("static_switch", StaticSwitch)(factory)
    yield
    for name in ("data_switch", "static_switch"):
        agents.base._AGENTS.pop(name)


def _switch_cfg(agent: str, switch: float | None = None, sweep: list | None = None) -> dict:
    cfg = _cfg(*APG_TINY)  # APG's config with the agent swapped (train.py's schema has APG's)
    cfg["agent"]["name"] = agent
    if switch is not None:
        cfg["agent"]["switch"] = switch
    if sweep is not None:
        cfg["sweep"] = {"agent": {"switch": sweep}}
    return cfg


def test_a_float_read_in_python_must_be_declared_static(branching_agents, tmp_path):
    """A data field is a runtime value inside the programs: an agent that reads one in
    Python gets an error naming the fix before training; declared static, the field is a
    constant of the program (the run trains) and cannot be swept."""
    with pytest.raises(ValueError, match=r"agent 'data_switch' reads one of its data fields"):
        run(_switch_cfg("data_switch"), tmp_path / "data")
    assert not list((tmp_path / "data").glob("checkpoints/*"))
    summary = run(_switch_cfg("static_switch", switch=1.0), tmp_path / "static")
    assert summary["env_steps"] > 0
    with pytest.raises(ValueError, match=r"sweep.agent.switch=\[0.0, 1.0\] is invalid; .*data"):
        run(_switch_cfg("static_switch", sweep=[0.0, 1.0]), tmp_path / "sweep")


def test_evaluate_names_each_member_and_matches_the_run(sweep_run):
    """evaluate.py on a sweep restores every member: its lists follow the members, named."""
    from agents.training.saved_run import evaluate_run

    run_dir, summary = sweep_run
    result = evaluate_run(run_dir, eval_envs=16)
    assert result["members"] == [f"learning_rate={r:g} seed {s}" for r in RATES for s in SEEDS]
    assert len(result["return_mean"]) == 4
    assert result["env_steps"] == summary["env_steps"]
