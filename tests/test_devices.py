"""VecEnv split across devices gives the same trajectories as one device.

Runs in a subprocess with XLA_FLAGS=--xla_force_host_platform_device_count=4, set before
JAX starts, as multi-device code must be tested on one machine.
"""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np, rlcart
    assert jax.local_device_count() == 4
    results = {}
    for devices in (None, 2, 4, "all"):
        venv, params = rlcart.make_vec("cartpole_v1", 64, devices=devices)
        batch = rlcart.randomize(jax.random.key(9), params, {"pole_mass": (0.05, 0.3)}, 64)

        @jax.jit
        def run(key):
            obs, state = venv.reset(key, batch)
            def body(carry, _):
                obs, state = carry
                action = (obs[:, 2] > 0).astype(jnp.int32)   # short episodes: many resets
                obs, state, reward, term, trunc, _ = venv.step(key, state, action, batch)
                return (obs, state), (obs, reward, term | trunc)
            return jax.lax.scan(body, (obs, state), None, length=300)[1]

        obs, reward, done = run(jax.random.key(0))
        assert int(done.sum()) > 300  # episodes of ~43 steps: about 450 resets
        results[devices] = np.asarray(obs)
    for devices, obs in results.items():
        np.testing.assert_array_equal(obs, results[None], err_msg=str(devices))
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
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=600
    )
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-3000:]
