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
  # conv2 stride 2, as figure 2 (experiments/global_view.yaml), whose feed-forward LA and LAT
  # jobs are this sweep's `same` ones. Stride 1: results/study/opposite_teacher_stride1.*
  network: { conv2_stride: 2 }
evaluation: { every: 100000, episodes: 100 }
