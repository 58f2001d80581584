# rlcart training: `python train.py agent=apg num_envs=4096`, `python train.py agent=ppo
# env=cartpole_v1`, sweeps with `-m agent.learning_rate=1e-3,3e-3`. Every key is checked
# (train.py turns this into frozen dataclasses) before anything is compiled.
defaults:
  - agent: apg
  - env: balance
  - _self_
  - optional tuned: ${agent}_${env}   # per agent-and-task defaults (configs/tuned/)

num_envs: 4096          # training envs per seed
seed: 0                 # seed k of num_seeds uses seed + k
num_seeds: 1            # independent seeds trained together with jax.vmap
total_steps: 10_000_000 # env steps per seed (rounded up to whole updates)
log_every: 10           # updates per jitted chunk and per log write
eval_every: 1           # chunks between evaluations (and one at the end)
eval_envs: 1024         # episodes per evaluation
checkpoint_every: 10    # chunks between checkpoints (and one at the end); 0: end only
resume: false           # continue from run_dir's last checkpoint
stop_when_solved: false # end at the first evaluation that meets env.solved_*
progress: true          # progress bar
diagnose_horizons: []   # e.g. [8,32,128]: log gradient diagnostics (diagnostics/) at each eval
video_every: 0          # every k-th eval: seed 0 episode strip (eval/rollout) + videos/*.gif
devices: null           # null: one device; all: every device (a CPU: one per core); or a count
distributed:            # several processes or hosts: jax.distributed.initialize before JAX starts
  enabled: false        # the fields left null are found from Slurm / Open MPI / Kubernetes
  coordinator_address: ${oc.env:RLCART_COORDINATOR_ADDRESS,null}  # host:port of process 0
  num_processes: ${oc.env:RLCART_NUM_PROCESSES,null}
  process_id: ${oc.env:RLCART_PROCESS_ID,null}
run_dir: runs/${now:%Y-%m-%d_%H-%M-%S}_${hydra:runtime.choices.agent}_${hydra:runtime.choices.env}

hydra:
  run:
    dir: ${run_dir}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
