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
  # (docs/studies.md), for every variant.
  num_envs: 16
  t_max: 5
  learning_rate: 0.0007
  beta: 0.001
  max_grad_norm: 0.5
  memory: 0
  # conv2 stride 2 (the fully connected layer sees 7x7 positions, not 13x13): the global
  # lone-learner study (sweeps/global_stride_study.yaml, five seeds, docs/studies.md). With
  # stride 1 LSTM-32's LAT and LAGT never started in one seed of five; with stride 2 every
  # seed of both learns, feed-forward is unchanged, and a job runs 2-3x faster.
  network: { conv2_stride: 2 }
evaluation: { every: 100000, episodes: 100 }
