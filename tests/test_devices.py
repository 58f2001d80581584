"""VecEnv split across devices gives the same trajectories as one device.

Runs in a subprocess with XLA_FLAGS=--xla_force_host_platform_device_count=4, set before
JAX starts, as multi-device code must be tested on one machine.
"""

import os
import subprocess
import sys
import textwrap

import seeding

SCRIPT = seeding.PRELUDE + textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np, rlcart
    from agents.training import evaluation
    assert jax.local_device_count() == 4
    results, evaluations = {}, {}
    policy = lambda o: (o[:, 2] > 0).astype(jnp.int32)  # each env's own arithmetic
    for devices in (None, 2, 4, "all"):
        venv, params = rlcart.make_vec("cartpole_v1", 64, devices=devices)
        batch = rlcart.randomize(seeding.key(9), params, {"pole_mass": (0.05, 0.3)}, 64)

        @jax.jit
        def run(key):
            obs, state = venv.reset(key, batch)
            def body(carry, _):
                obs, state = carry
                action = (obs[:, 2] > 0).astype(jnp.int32)   # short episodes: many resets
                obs, state, reward, term, trunc, _ = venv.step(key, state, action, batch)
                return (obs, state), (obs, reward, term | trunc)
            return jax.lax.scan(body, (obs, state), None, length=300)[1]

        obs, reward, done = run(seeding.key(0))
        assert int(done.sum()) > 300  # episodes of ~43 steps: about 450 resets
        results[devices] = np.asarray(obs)
        # The trainer's evaluation on the split batch: the same episodes.
        act = lambda params, obs, key, deterministic: policy(obs)
        metrics = jax.jit(lambda key: evaluation.evaluate(venv, batch, act, None, key))
        evaluations[devices] = jax.device_get(metrics(seeding.key(5)))
        # rollout: the same loop per device, its per-step sums over envs combined once.
        obs0, state0 = venv.reset(seeding.key(0), batch)
        roll = jax.jit(lambda o, s: venv.rollout(policy, o, s, batch, 300))
        last, _, sums = roll(obs0, state0)
        if rlcart.native.available():  # each device its own copy of the kernel's call
            calls = roll.lower(obs0, state0).compile().as_text().count(
                'custom_call_target="' + rlcart.native.TARGET + '"'
            )
            assert calls == venv.device_count, (devices, calls)
        np.testing.assert_array_equal(np.asarray(last), np.asarray(obs[-1]), err_msg=str(devices))
        np.testing.assert_array_equal(np.asarray(sums["episodes"]), np.asarray(done.sum(1)))
        np.testing.assert_allclose(np.asarray(sums["reward"]), np.asarray(reward.sum(1)))
    for devices, obs in results.items():
        np.testing.assert_array_equal(obs, results[None], err_msg=str(devices))
        for k, v in evaluations[None].items():  # only the order of the sums over envs differs
            np.testing.assert_allclose(evaluations[devices][k], v, rtol=1e-6, err_msg=k)
    # The sharded step's gradients (through shard_map, across resets) against float64
    # finite differences, in the policy weights and the shared physics parameters.
    from jax.test_util import check_grads
    with jax.enable_x64(True):
        venv, params = rlcart.make_vec("balance", 16, devices=4, max_steps=25)  # resets
        def ret(w, p):
            obs, state = venv.reset(seeding.key(3), p)
            def body(carry, _):
                obs, state = carry
                obs, state, reward, *_ = venv.step(None, state, jnp.tanh(obs @ w)[:, None], p)
                return (obs, state), reward
            return jax.lax.scan(body, (obs, state), None, length=60)[1].mean()
        w = jnp.array([0.1, 0.3, 2.0, 0.5])
        check_grads(jax.jit(ret), (w, params), order=1, modes=("fwd", "rev"), eps=1e-6)
    try:
        rlcart.make_vec("cartpole_v1", 66, devices=4)
    except ValueError as err:
        assert "num_envs=66 does not divide into devices=4" in str(err), err
    else:
        raise AssertionError("66 envs on 4 devices should be refused")
    print("ok")
    """
)


def test_one_two_four_devices_agree():
    env = dict(os.environ, XLA_FLAGS=seeding.xla_flags("--xla_force_host_platform_device_count=4"))
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=600
    )
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-3000:]


TRAIN_SCRIPT = seeding.PRELUDE + textwrap.dedent(
    """
    import sys, tempfile
    from pathlib import Path
    import jax, numpy as np
    from agents.training import run_directory
    from agents.training.cli import compose_config
    from agents.training.config import parse_config
    from agents.training.trainer import Trainer, run
    assert jax.device_count() == 4

    def cfg(*overrides):
        return compose_config(sys.argv[1], "progress=false", seeding.seed_arg(), *overrides)

    def first_moments(saved):
        # Each optimiser's first moment (Adam's mu) as one vector: after one update, (1 - b1)
        # times the clipped gradient of that update.
        return {
            name: np.concatenate([np.ravel(leaf) for leaf in jax.tree.leaves(
                jax.tree_util.tree_map_with_path(
                    lambda path, x: x if "'mu'" in jax.tree_util.keystr(path) else None, opt
                ))]).astype(np.float64)
            for name, opt in saved.items() if name.endswith("opt") or name == "opt_state"
        }

    # One update each, one optimiser step (PPO's one epoch of one minibatch, SHAC's critic
    # one iteration): what is compared is the gradient that step took, before Adam divides
    # it by its own magnitude (a component near 0 comes out as +-1 either way).
    JOBS = {
        "apg": (("agent=apg", "env=balance", "num_envs=64", "agent.horizon=20",
                 "total_steps=1280", "agent.normalize_obs=false"), ("null", "2", "4")),
        "ppo": (("agent=ppo", "env=cartpole_v1", "num_envs=8", "agent.num_steps=32",
                 "total_steps=256", "agent.update_epochs=1", "agent.num_minibatches=1"),
                ("null", "4")),
        "shac": (("agent=shac", "env=swingup", "num_envs=64", "agent.horizon=8",
                  "total_steps=512", "agent.normalize_obs=false", "agent.critic_iterations=1",
                  "agent.num_minibatches=1"), ("null", "2", "4")),
    }
    COMMON = ("log_every=1", "eval_envs=64", "stop_when_solved=false")
    for name, (overrides, device_counts) in JOBS.items():
        moments = {}
        for devices in device_counts:
            with tempfile.TemporaryDirectory() as tmp:
                config = cfg(*overrides, *COMMON, f"devices={devices}")
                summary = run(config, Path(tmp))
                newest = run_directory.latest_checkpoint(Path(tmp) / "checkpoints")
                saved = run_directory.checkpoint_state(newest)
            count = 1 if devices == "null" else int(devices)
            assert summary["devices"] == count and summary["updates"] == 1, summary
            assert Trainer(*parse_config(config)).eval_venv.device_count == count
            moments[devices] = first_moments(saved)
        assert moments["null"], "no optimiser state found"
        for devices, mu in moments.items():
            # Splitting the env batch changes only the order of the sums over envs (partial
            # sums per device, then across devices): float32 rounding, amplified only by one
            # window's backpropagation (measured on an AMD EPYC, seed offsets 7 and 13: at
            # most 1.1e-6 of the gradient's norm, SHAC's on swingup). Splitting wrongly
            # changes the mean over envs itself: on SHAC's swing-up window, leaving out 16
            # or 32 of the 64 envs moved it by 0.23-0.33 of its norm, as did taking one
            # device's 16 or 32 envs alone (a gradient not reduced).
            assert mu.keys() == moments["null"].keys()
            for opt, ref in moments["null"].items():
                gap = np.linalg.norm(mu[opt] - ref) / np.linalg.norm(ref)
                assert gap <= 1e-4, (name, devices, opt, gap)
        print(name, "ok")
    try:
        Trainer(*parse_config(cfg("num_envs=66", "devices=4")))
    except ValueError as err:
        assert "config.num_envs=66 is invalid; expected a multiple of the 4 devices" in str(err)
    else:
        raise AssertionError("66 envs on 4 devices should be refused")
    print("ok")
    """
)


def test_training_on_one_two_four_devices_agrees():
    """APG, PPO and SHAC take the same gradient step on 1, 2 and 4 devices, and evaluate
    on as many. What is compared is made to differ only by the order of sums over envs: one
    update, whose gradient (the optimiser's first moment) is compared before Adam divides it
    by its magnitude, since trained parameters and their evaluations carry any rounding
    difference through Adam's normalisation, a swing-up's chaos and an argmax of two nearly
    equal logits to any size (SHAC's swing-up return, the same parameters evaluated on 1
    and 2 devices: 1e-4 apart, measured). APG runs with normalize_obs=false: with it, the
    batch statistics' last bit depends on the split, and a random-init high-gain policy's
    20-step gradient amplifies that (a 1e-7 change of the mean on one device moves the
    gradient by 0.7%, measured). The evaluation's split is checked on its own in
    test_one_two_four_devices_agree, with a policy whose arithmetic is each env's own."""
    env = dict(os.environ, XLA_FLAGS=seeding.xla_flags("--xla_force_host_platform_device_count=4"))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    result = subprocess.run(
        [sys.executable, "-c", TRAIN_SCRIPT, os.path.join(root, "configs")],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
        cwd=root,
    )
    assert result.returncode == 0 and result.stdout.strip().endswith("ok"), (
        result.stdout[-2000:] + result.stderr[-3000:]
    )


def test_use_cpu_cores_sets_devices_and_fusion():
    """use_cpu_cores() before JAX starts gives one device per core and XLA's multi-output
    fusion (a loop with two outputs compiles to one tuple-shaped fusion); an existing
    --xla_backend_extra_options list is extended, not replaced; after JAX has started it
    refuses with a message."""
    from rlcart.vec import with_backend_option

    opt = "xla_cpu_use_multi_output_fusion"
    assert with_backend_option("", opt) == f"--xla_backend_extra_options={opt}"
    assert with_backend_option("--a=1 --xla_backend_extra_options=x=2", opt) == (
        f"--a=1 --xla_backend_extra_options=x=2,{opt}"
    )
    same = f"--xla_backend_extra_options={opt}"
    assert with_backend_option(same, opt) == same
    script = textwrap.dedent(
        """
        import os, jax, jax.numpy as jnp, rlcart
        assert rlcart.use_cpu_cores(3) == 3
        assert "xla_cpu_use_multi_output_fusion" in os.environ["XLA_FLAGS"]
        assert jax.device_count() == 3
        x = jnp.ones(4096)
        text = jax.jit(lambda x: (jnp.sin(x) * 2, jnp.sin(x) + 1)).lower(x).compile().as_text()
        assert "(f32[4096]{0}, f32[4096]{0}) fusion(" in text, text
        try:
            rlcart.use_cpu_cores()
        except RuntimeError as err:
            assert "before JAX creates its first array" in str(err)
        else:
            raise AssertionError("a second call after JAX started should be refused")
        print("ok")
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
