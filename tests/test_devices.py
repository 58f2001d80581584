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
    assert jax.local_device_count() == 4
    results = {}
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
        # rollout: the same loop per device, its per-step sums over envs combined once.
        obs0, state0 = venv.reset(seeding.key(0), batch)
        policy = lambda o: (o[:, 2] > 0).astype(jnp.int32)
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
    from agents.training import checkpoint
    from agents.training.cli import compose_config
    from agents.training.config import parse_config
    from agents.training.driver import run
    from agents.training.trainer import Trainer
    assert jax.device_count() == 4

    def cfg(*overrides):
        return compose_config(sys.argv[1], "progress=false", seeding.seed_arg(), *overrides)

    APG = ("agent=apg", "env=balance", "num_envs=64", "agent.horizon=20", "total_steps=6400",
           "log_every=5", "eval_envs=64", "stop_when_solved=false", "agent.normalize_obs=false")
    JOBS = {
        "apg": (APG, ("null", "2", "4")),
        "ppo": (("agent=ppo", "env=cartpole_v1", "num_envs=8", "agent.num_steps=32",
                 "total_steps=2560", "log_every=5", "eval_envs=64"), ("null", "4")),
        "shac": (("agent=shac", "env=swingup", "num_envs=64", "agent.horizon=8",
                  "total_steps=2560", "log_every=5", "eval_envs=64", "stop_when_solved=false",
                  "agent.normalize_obs=false", "agent.critic_iterations=2"), ("null", "2", "4")),
    }
    for name, (overrides, device_counts) in JOBS.items():
        runs = {}
        for devices in device_counts:
            with tempfile.TemporaryDirectory() as tmp:
                summary = run(cfg(*overrides, f"devices={devices}"), Path(tmp))
                saved = checkpoint.state_dict(checkpoint.latest(Path(tmp) / "checkpoints"))
                learned = ("params", "actor", "critic", "target")  # APG/PPO; SHAC
                params = jax.tree.leaves({k: saved[k] for k in learned if k in saved})
            assert summary["devices"] == (1 if devices == "null" else int(devices))
            runs[devices] = (params, summary)
        ref_params, ref = runs["null"]
        for devices, (params, summary) in runs.items():
            # Splitting the env batch changes only the order of the sums over envs (partial
            # sums per device, then across devices). Measured over five seeds on an AMD
            # EPYC, after 5 updates: APG's and PPO's parameters within 6e-8 (an ulp) and
            # their evaluations equal; SHAC's parameters within 1.8e-6, and its swing-up
            # evaluation, 240 chaotic steps that amplify that, within 3.6e-5 relative in
            # the mean return and 3e-4 in its std (a difference of two large sums). The
            # bounds are about 6-10x those; splitting wrongly (a device's envs dropped or
            # their gradient not reduced) moves parameters by a step size, 1e-3 or more.
            for a, b in zip(ref_params, params, strict=True):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-5, err_msg=f"{name} {devices}")
            # PPO's CartPole-v1 policy is an argmax of two logits that 5 updates leave
            # nearly equal, so an ulp of its parameters flips actions and a flip ends or
            # lengthens an episode: on an AMD EPYC its mean length on 4 devices against 1
            # was 193.6 against 198.2 (RLCART_TEST_SEED=3) and 62.9 against 53.2 (seed 1).
            # Its parameters above are what tell a wrong split of its training; a wrong
            # split of the evaluation (the same code for every agent) shows in APG's and
            # SHAC's, whose policies are continuous.
            for k, v in ref["final_eval"].items():
                got = summary["final_eval"][k]
                if name == "ppo":
                    assert np.all(np.isfinite(got)), (k, got)
                    continue
                rtol = 3e-3 if k == "return_std" else 3e-4
                np.testing.assert_allclose(v, got, rtol=rtol, err_msg=k)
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
    """APG, PPO and SHAC train to the same parameters and
    evaluation on 1, 2 and 4 devices. APG runs with normalize_obs=false: with it, the
    batch statistics' last bit depends on the split, and a random-init high-gain policy's
    20-step gradient amplifies that (a 1e-7 change of the mean on one device moves the
    gradient by 0.7%, measured), so runs agree in distribution but not to the ulp."""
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
