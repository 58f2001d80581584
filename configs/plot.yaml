# `python plot.py runs=[runs/a,runs/b] out=curves.png`: learning curves of train.py runs in
# one image, two panels: the metric against env steps (left) and against wall-clock seconds
# since each run's first event (right). One line per run, the mean over its seeds, shaded
# over seeds (min to max, or mean +- std) when it has several.
runs: ???                # train.py run directories, e.g. [runs/apg,runs/ppo]
out: curves.png          # output image; the format follows the suffix (.png, .svg, .pdf, ...)
labels: []               # one legend label per run, e.g. [APG,PPO]; []: agent names (config.json)
metric: eval/return_mean # scalar tag to plot, e.g. train/episode_return, eval/success
spread: minmax           # band over seeds: minmax (min to max) or std (mean +- one std)
dpi: 100                 # pixels per inch; the image is 11 x 4 inches
log_steps: false         # env steps on a log axis (for agents whose budgets differ 10x)

defaults:
  - _self_
  - override hydra/job_logging: stdout   # no plot.log in the working directory

hydra:
  run:
    dir: .
  output_subdir: null    # no .hydra/ folder: plotting writes nothing but `out`
  job:
    chdir: false
