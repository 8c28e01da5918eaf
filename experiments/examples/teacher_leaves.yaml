# The example of docs/your-experiment.md: the local view's first level (the paper's figure 4
# starts here), with the teacher's behaviour and the learner's planes left to the sweep.
view: local
local_radius: 3
channels: LAT
curriculum:
  - { level: 0, steps: 250000 }
learner:
  num_envs: 16
  memory: 32
  learning_rate: 0.0007
evaluation: { every: 25000, episodes: 100 }
