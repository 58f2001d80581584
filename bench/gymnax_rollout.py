"""One gymnax row of the simulator benchmark, run in the anchors' own environment
(`make bench` builds .venv-anchors: gymnax 1.1.0 needs Gymnasium < 1.4, which the
project's environment must not be downgraded to). Prints one JSON line: compile_s, run_s,
episodes, kernels_per_step and the versions it ran with.

    .venv-anchors/bin/python bench/gymnax_rollout.py NUM_ENVS STEPS POLICY REPEATS
"""

from __future__ import annotations

import json
import sys

import gymnax
from machine_info import versions
from rollouts import bench_jax, vmapped_rollout


def gymnax_vmap(num_envs, steps, pol):
    return vmapped_rollout(*gymnax.make("CartPole-v1"), num_envs, steps, pol)


if __name__ == "__main__":
    num_envs, steps, pol, repeats = sys.argv[1:5]
    row = bench_jax(gymnax_vmap, int(num_envs), int(steps), pol, int(repeats))
    print(json.dumps({**row, "versions": versions()}))
