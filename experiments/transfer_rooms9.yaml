# Zero-shot transfer: the local-view curriculum, then rooms9 (3x3 rooms) without learning.
# The evaluation stage reports success with the teacher shown and with it masked.
view: local
channels: LAT
curriculum:
  - { level: 0, steps: 1000000 }
  - { level: 1, steps: 1000000 }
  - { level: 2, steps: 1000000 }
  - { level: 3, steps: 1000000 }
  - { level: rooms9, learn: false }
learner:
  num_envs: 16
  memory: 32
  learning_rate: 0.0007
evaluation: { every: 100000, episodes: 100 }
