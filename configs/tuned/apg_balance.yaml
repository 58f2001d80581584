# @package _global_
# APG on balance: 4096 envs, 100-step windows carried from update to update. The run ends
# at the first evaluation where 99% of 1,024 episodes last 500 steps: the seed's reward does
# not see the cart's position, so after that the success rate wanders (50-100%) with the
# cart's slow drift while the pole stays up.
total_steps: 20_480_000
log_every: 5
stop_when_solved: true
