# Global view, level 1 (the paper's Figure 2). The sweep varies channels and memory.
view: global
channels: LAGT
curriculum:
  - { level: 1, steps: 1000000 }
learner:
  algorithm: a2c
  # 16 envs, as the paper's 16 A3C workers. 64 envs ran at the same steps/s but learned far
  # slower per step (4x fewer updates): feed-forward LAT reached 44.6 steps to goal after 400k
  # steps with 64, 17.7 after 250k with 16. t_max 5 and beta 0.001: the lone-learner study
  # (reports/README.md), for every variant.
  num_envs: 16
  t_max: 5
  learning_rate: 0.0007
  beta: 0.001
  max_grad_norm: 0.5
  memory: 0
evaluation: { every: 100000, episodes: 100 }
