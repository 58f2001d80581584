"""What runs agents: the run's config (`config`), its compiled programs (`trainer`; compiled
or loaded from the program store by `programs`), the loop (`driver`, with `records`,
`progress`, `signals`, `watchdog`, `rundir`), TensorBoard tracking (`tracking`),
checkpoints (`checkpoint`), evaluation of a policy (`evaluation`, `robustness`), a saved
run's evaluation and videos (`saved_run`, `video`), learning curves (`plotting`) and the
command line's Hydra glue (`cli`). Nothing in `agents/algorithms/` imports from here."""
