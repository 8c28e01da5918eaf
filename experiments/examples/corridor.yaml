# The map example of docs/your-experiment.md: a learner under the local view, seeing the
# walls, itself and the teacher (a channel list), on the level the sweep picks.
view: local
local_radius: 3
channels: [L, A, T]
curriculum:
  # levels/corridor.txt: level 1's two rooms pulled seven cells apart. The sweep's `level`
  # axis sets this stage's level.
  - { level: { map: corridor }, steps: 300000 }
learner:
  num_envs: 16
  memory: 32
  learning_rate: 0.0007
evaluation: { every: 30000, episodes: 100 }
