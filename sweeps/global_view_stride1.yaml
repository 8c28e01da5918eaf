# Figure 2's sweep as it ran until session 12, with conv2 stride 1: the baseline of the global
# view's lone-learner studies (sweeps/global_lone_learner_study.yaml,
# sweeps/global_stride_study.yaml; docs/studies.md). Its 40 jobs are those shipped as
# results/paper/global_view.* until session 12 (the same ids; copied from runs/global_view/
# when that folder still holds them).
experiment: ../experiments/global_view.yaml
axes:
  channels: [LA, LAG, LAT, LAGT]
  memory: [0, 32]
seeds: [1, 2, 3, 4, 5]
default_profile: study
profiles:
  study: { steps_scale: 1.0, set: { learner.network.conv2_stride: 1 } }
