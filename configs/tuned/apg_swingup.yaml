# @package _global_
# APG on swingup: 1,024 envs, 100-step windows, 20 M env steps (about 30 s on 2 CPU cores);
# measured eval return -323 (REFERENCES.md: energy pumping + LQR about -450).
num_envs: 1024
total_steps: 20_480_000
