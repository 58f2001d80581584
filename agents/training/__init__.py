"""What runs agents: the run's config (`config`); training (`trainer`: `Trainer` builds a
run's compiled programs, `train` runs them chunk by chunk, `run` is train.py's entry);
compiling them ahead of time and the program store (`compilation`); what a run reports:
TensorBoard, the evaluations between chunks, videos (`reporting`); its supervision:
progress, signals, the watchdog (`supervision`); its run directory: lock, resume check,
checkpoints (`run_directory`); evaluating a policy and the robustness grid (`evaluation`);
a saved run's evaluation, videos and transfer (`saved_run`, evaluate.py's); learning curves
(`plotting`) and the command line's Hydra glue (`cli`). Nothing in `agents/algorithms/`
imports from here."""
