# The negatively correlated teacher (paper's appendix): the teacher walks to the goal site
# diagonally across the goal's room. Global view, level 1.
view: global
channels: LAT
teacher: { goal: opposite }
curriculum:
  - { level: 1, steps: 1000000 }
learner:
  num_envs: 16
  memory: 0
  learning_rate: 0.0007
evaluation: { every: 100000, episodes: 100 }
