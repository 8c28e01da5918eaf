# The lone-learner study on the global view, round 2. In round 1
# (sweeps/global_lone_learner_study.yaml, LA and LAGT, seeds 1 and 3) conv2 stride 2 was the
# one setting under which the lone learner (LA, LSTM-32, level 1) started to learn at all, and
# it also started LAGT in both seeds. Before it can become the global view's default it must
# hold on five seeds and leave the other variants no worse: here all four variants, seeds 1-5,
# LSTM-32 and feed-forward, against the defaults' own jobs (stride 1: figure 2's jobs until
# session 12, shipped in results/study/global_view_stride1.*). LSTM-32's LA and LAGT of seeds 1 and 3 are round 1's jobs
# (the same ids, copied when both sweeps share a runs folder).
# Results: docs/studies.md, sections 2 and 3.
experiment: ../experiments/global_view.yaml
axes:
  setting:
    - label: conv2_stride_2
      set: { learner.network.conv2_stride: 2 }
  channels: [LA, LAG, LAT, LAGT]
  memory: [32, 0]
seeds: [1, 2, 3, 4, 5]
default_profile: study
profiles:
  study: { steps_scale: 1.0 }
