# rlcart training: `python train.py agent=apg num_envs=4096`, `python train.py agent=ppo
# env=cartpole_v1`, sweeps with `-m agent.learning_rate=1e-3,3e-3`. The defaults of every
# key live in the dataclasses (agents.training.config.TrainConfig, each agent's config; the
# agent and env groups have one entry per registered agent and task), put in Hydra's
# ConfigStore by agents.training.cli; `python train.py --cfg job` prints them all. Every
# key is checked before anything is compiled.
defaults:
  - train_schema
  - agent: apg
  - env: balance
  - _self_
  - optional tuned: ${agent}_${env}   # per agent-and-task defaults (configs/tuned/)
  - override hydra/job_logging: stdout   # no train.log: Hydra writes nothing into a run

distributed:            # several processes or hosts: jax.distributed.initialize before JAX starts
  enabled: false        # the fields left null are found from Slurm / Open MPI / Kubernetes
  coordinator_address: ${oc.env:RLCART_COORDINATOR_ADDRESS,null}  # host:port of process 0
  num_processes: ${oc.env:RLCART_NUM_PROCESSES,null}
  process_id: ${oc.env:RLCART_PROCESS_ID,null}
run_dir: runs/${now:%Y-%m-%d_%H-%M-%S}_${hydra:runtime.choices.agent}_${hydra:runtime.choices.env}

# Hydra's own output goes nowhere (no .hydra/ folder, no log file), and its run directory is
# the working one: the run makes `run_dir` itself once its config is checked and the folder
# is free, so a refused run (a bad value, a folder in use, a changed resume) writes nothing.
# A multirun's jobs each get Hydra's folder under hydra.sweep.dir.
hydra:
  run:
    dir: .
  output_subdir: null
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
