"""Agents: what an agent is, and the built-in algorithms.

`agents.base` is the plug-in API (the `Agent` bundle of pure functions and the registry),
`agents.hparams` the typed configs, `agents.networks` and `agents.parts` the pieces agents
share, and `agents.algorithms` one module per built-in algorithm; importing this package
registers them. What runs agents (the trainer, its config, checkpoints, evaluation, media,
plots, the command line) is `agents.training`.
"""

from agents import algorithms  # noqa: F401  (the built-ins register themselves)
