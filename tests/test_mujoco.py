"""rlcart's model of MuJoCo's cart-pole (`inverted_pendulum_v5`) against MuJoCo itself
(Gymnasium's InvertedPendulum-v5, the `mujoco` extra): the constants, one step and
open-loop trajectories from the same states under the same actions, the transfer command
and the whole sim-to-sim workflow at reduced size."""

import json
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import seeding

import rlcart
from rlcart.adapters import mujoco as mj
from rlcart.systems import slider_limit

pytest.importorskip("mujoco")  # make test installs the extra: CI runs everything below

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mujoco_env():
    env = mj.make_env()
    env.reset(seed=seeding.seed(0))
    return env


def test_task_constants_are_mujocos(mujoco_env):
    _, params = rlcart.make(mj.TASK)
    for name, value in mj.model_params(mujoco_env).items():
        assert float(getattr(params, name)) == pytest.approx(value, rel=1e-12, abs=1e-15), name


def _states(rng, n, x_range):
    return np.stack(
        [
            rng.uniform(*x_range, n),
            rng.uniform(-1, 1, n),
            rng.uniform(-0.2, 0.2, n),
            rng.uniform(-1, 1, n),
        ],
        1,
    )


def test_one_step_matches_mujoco_away_from_the_slider_limit(mujoco_env, x64):
    """From 100 random states with |x| < 0.8 (the limit is not touched in one step), MuJoCo's
    step and rlcart's RK4 step agree to float64 rounding (measured 9e-16)."""
    rng = seeding.rng(0)
    states = _states(rng, 100, (-0.8, 0.8))
    # MuJoCo's action space is float32: draw its actions, and give rlcart the same force.
    actions = rng.uniform(-3, 3, 100).astype(np.float32).astype(np.float64) / 3.0
    expected = mj.step_from(mujoco_env, states, actions)
    mine = np.asarray(mj.model_step()(jnp.asarray(states), jnp.asarray(actions)))
    np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-12)


def test_one_step_at_the_slider_limit_matches_mujoco(x64):
    """MuJoCo's soft slider limit (solref, solimp, invweight0; rlcart.systems.slider_limit):
    from 100 states with |x| in [0.9, 1.02], where the cart is at or reaches the limit
    within the step, MuJoCo's step and rlcart's agree to float64 rounding (measured 1.3e-15;
    the Hunt-Crossley wall that stood in for it was 1.2 off). rlcart solves the limit's
    constraint in closed form, MuJoCo iteratively to its tolerance (1e-8): one state in 2,000
    differs by 5.6e-7 then, 2.5e-12 with MuJoCo's solver run to 1e-15, as here.

    The limit acts on many of them and not on all, by construction: 30 start 2-20 mm into
    it moving in at 1-1.5 m/s, where the reference acceleration that pushes back (more than
    50 m/s^2 from its damping alone) beats the most the motor and the pole can pull the cart
    away (300 N on 15.5 kg, about 20 m/s^2); 30 start 50-100 mm short of it moving away,
    and in 0.04 s no more than 20 m/s^2 brings them 17 mm closer; 40 are drawn across the
    range, mostly moving in, to reach it within the step or not."""
    mujoco_env = mj.make_env()
    mujoco_env.reset(seed=seeding.seed(0))
    model = mujoco_env.unwrapped.model
    model.opt.tolerance = model.opt.ls_tolerance = 1e-15
    rng = seeding.rng(2)
    deep, clear = slice(0, 30), slice(30, 60)
    states = _states(rng, 100, (0.9, 1.02))
    states[:, 1] = rng.uniform(-0.5, 1.5, 100)  # mostly into it
    states[deep, 0], states[deep, 1] = rng.uniform(1.002, 1.02, 30), rng.uniform(1.0, 1.5, 30)
    states[clear, 0], states[clear, 1] = rng.uniform(0.9, 0.95, 30), rng.uniform(-1.0, 0.0, 30)
    side = rng.choice([-1.0, 1.0], 100)
    states[:, :2] *= side[:, None]
    actions = rng.uniform(-3, 3, 100).astype(np.float32).astype(np.float64) / 3.0
    expected = mj.step_from(mujoco_env, states, actions)
    mine = np.asarray(mj.model_step()(jnp.asarray(states), jnp.asarray(actions)))
    np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-12)
    _, params = rlcart.make(mj.TASK)
    unlimited = params.replace(**{name: None for name in slider_limit.FIELDS})
    free = np.asarray(mj.model_step(unlimited)(jnp.asarray(states), jnp.asarray(actions)))
    pressed = np.abs(free - expected).max(1) > 1e-3
    assert pressed[deep].all() and not pressed[clear].any(), np.flatnonzero(pressed)


def test_open_loop_trajectories_match_mujoco(mujoco_env, x64):
    """20 steps (0.8 s) open loop under the same small random actions from MuJoCo's reset
    with the pole tilted 0.02 rad and 0.05 rad/s further, while it falls: the unstable pole
    amplifies rounding, and the trajectories still agree to 1e-10. The pole ends 0.39-0.81
    rad from upright over ten seeds (from the reset alone, how far it falls depends on the
    seed: 0.0195 rad for one of five)."""
    step = mj.model_step()
    rng = seeding.rng(1)
    obs, _ = mujoco_env.reset(seed=seeding.seed(3))
    mujoco_state = mj.to_rlcart(obs)[None]
    tilt = np.sign(mujoco_state[0, 2])
    mujoco_state[0, 2:] += [0.02 * tilt, 0.05 * tilt]  # tilted and falling further
    mine = jnp.asarray(mujoco_state)
    for _ in range(20):
        action = np.asarray([rng.uniform(-0.06, 0.06)], np.float32).astype(np.float64) / 3.0
        mujoco_state = mj.step_from(mujoco_env, mujoco_state, action)
        mine = step(mine, jnp.asarray(action))
    np.testing.assert_allclose(np.asarray(mine), mujoco_state, rtol=0, atol=1e-10)
    assert np.abs(mujoco_state[0, 2]) > 0.1, mujoco_state  # the pole fell some way


def test_transfer_refuses_a_run_of_another_task(tmp_path):
    from agents.training.cli import compose_config
    from agents.training.saved_run import evaluate_run
    from agents.training.trainer import run

    cfg = compose_config(
        ROOT / "configs",
        "progress=false",
        seeding.seed_arg(),
        "num_envs=16",
        "agent.horizon=10",
        "total_steps=160",
        "log_every=1",
        "eval_envs=16",
    )
    run(cfg, tmp_path)
    with pytest.raises(ValueError, match=r"evaluate.transfer='InvertedPendulum-v5' is invalid"):
        evaluate_run(tmp_path, transfer="InvertedPendulum-v5")
    with pytest.raises(ValueError, match=r"evaluate.transfer='Hopper-v5' is invalid; expected"):
        evaluate_run(tmp_path, transfer="Hopper-v5")
    double = r"InvertedDoublePendulum-v5 is modelled by env=inverted_double_pendulum_v5"
    with pytest.raises(ValueError, match=double):
        evaluate_run(tmp_path, transfer="InvertedDoublePendulum-v5")


def test_sim2sim_example_identifies_trains_and_transfers(tmp_path):
    """examples/sim2sim.py at reduced size: MuJoCo's constants identified from its own
    trajectories (each within 10%), a better held-out prediction than the wrong model's,
    and the APG policy trained in rlcart on the identified constants balancing MuJoCo for
    1,000 steps through evaluate.py's transfer= (transfer.json). Over five seeds: every
    constant within 0.45%, the held-out error 1e-4 to 1.2e-3 times the wrong model's, and
    20 of 20 MuJoCo episodes balanced (the bound is 18), never reaching the slider's
    limit."""
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "sim2sim.py"),
            "--small",
            f"--seed={seeding.seed(0)}",
            f"--out={tmp_path}",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report == json.loads((tmp_path / "sim2sim_small.json").read_text())
    for name, error in report["identify"]["relative_error"].items():
        assert abs(error) < 0.10, (name, error)
    prediction = report["prediction_rms_theta"]
    assert prediction["identified"] < 0.1 * prediction["wrong"]
    run = report["runs"]["identified (APG)"]
    assert run["mujoco_success"] >= 0.9 and run["mujoco_return_mean"] >= 900.0, run
    assert 0.0 < run["mujoco_max_abs_x"] < 0.99, run  # the slider's limit never engages
    assert (tmp_path / "mujoco_trajectories.png").stat().st_size > 10_000
