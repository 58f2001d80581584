# `python evaluate.py run_dir=runs/...`: evaluate a trained run's last checkpoint.
run_dir: ???        # a train.py run directory (with config.json and checkpoints/)
eval_envs: 1024     # episodes per seed, from the task's reset distribution
seed: 0             # evaluation key
render: false       # also write a video of one episode per seed to run_dir/videos/
video_format: gif   # gif or mp4 (H.264)

hydra:
  run:
    dir: ${run_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
