"""The renderers of README.md's and docs/'s blocks, one module per source of data;
importing the package registers them all in `core.RENDERERS`."""

from rendering import (  # noqa: F401  (each module registers its renderers)
    double_pendulum,
    gradients,
    parity,
    seeds,
    simulator,
    tasks,
    training,
)
