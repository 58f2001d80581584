# `python evaluate.py run_dir=runs/...`: evaluate a trained run's last checkpoint. The keys
# and their defaults: agents.training.saved_run.EvaluateConfig (`--cfg job` prints them).
defaults:
  - evaluate_schema
  - _self_
  - override hydra/job_logging: stdout   # no evaluate.log

# Hydra writes nothing: evaluate.py writes eval.json (and videos) into `run_dir` once it has
# found a run there, and nothing anywhere when it has not.
hydra:
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
