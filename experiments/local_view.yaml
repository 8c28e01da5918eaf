# Local view (7x7 window), curriculum over levels 0 -> 1 -> 2 -> 3 (the paper's Figure 4).
view: local
local_radius: 3
channels: LAGT
curriculum:
  - { level: 0, steps: 1000000 }
  - { level: 1, steps: 1000000 }
  - { level: 2, steps: 1000000 }
  - { level: 3, steps: 1000000 }
learner:
  num_envs: 16
  memory: 32
  learning_rate: 0.0007
evaluation: { every: 100000, episodes: 100 }
