# `python evaluate.py run_dir=runs/...`: evaluate a trained run's last checkpoint. The keys
# and their defaults: agents.training.saved_run.EvaluateConfig (`--cfg job` prints them).
defaults:
  - evaluate_schema
  - _self_

hydra:
  callbacks:
    run_dir_check:         # a run_dir that is a file or unwritable: one line, status 2
      _target_: agents.training.cli.RunDirCheck
  run:
    dir: ${run_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
