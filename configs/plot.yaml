# `python plot.py runs=[runs/a,runs/b] out=curves.png`: learning curves of train.py runs in
# one image, two panels: the metric against env steps (left) and against wall-clock seconds
# since each run's first event (right). The keys and their defaults:
# agents.training.plotting.PlotConfig (`--cfg job` prints them).
defaults:
  - plot_schema
  - _self_
  - override hydra/job_logging: stdout   # no plot.log in the working directory

hydra:
  run:
    dir: .
  output_subdir: null    # no .hydra/ folder: plotting writes nothing but `out`
  job:
    chdir: false
