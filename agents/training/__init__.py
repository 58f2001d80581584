"""What runs agents: the run's config (`config`), the driver and its loop (`driver`),
TensorBoard tracking (`tracking`), checkpoints (`checkpoint`), evaluation of a policy
(`evaluation`, `robustness`), a saved run's evaluation and videos (`saved_run`, `video`),
learning curves (`plotting`) and the command line's Hydra glue (`cli`). Nothing in
`agents/algorithms/` imports from here."""
