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
  # conv2 stride 2, the network of figure 2 (experiments/global_view.yaml). With stride 1 seed 3's
  # LAG and LAGT never left the uniform policy on level 1 and so failed levels 2 and 3 (the
  # stride-1 results are kept: sweeps/curriculum_stride1.yaml, results/study/curriculum_stride1.*).
  network: { conv2_stride: 2 }
evaluation: { every: 100000, episodes: 100 }
