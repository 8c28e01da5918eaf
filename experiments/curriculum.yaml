# Global view curriculum, LSTM-32 (the paper's Figure 3): level 1 -> 2 -> 3 with weights carried.
# The sweep's `schedule` axis compares it with from-scratch training on levels 2 and 3.
view: global
channels: LAGT
curriculum:
  - { level: 1, steps: 1000000 }
  - { level: 2, steps: 1000000 }
  - { level: 3, steps: 1000000 }
learner:
  num_envs: 16
  memory: 32
  learning_rate: 0.0007
evaluation: { every: 100000, episodes: 100 }
