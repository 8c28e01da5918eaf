# A tiny two-stage run for tests: seconds, not minutes.
view: global
channels: LAT
curriculum:
  - { level: 0, steps: 12800 }
  - { level: 1, steps: 12800 }
learner:
  num_envs: 16
  t_max: 10
  network: { conv1_channels: 4, conv2_channels: 8, hidden: 32 }
evaluation: { every: 6400, episodes: 8 }
recorded_episodes: 1
