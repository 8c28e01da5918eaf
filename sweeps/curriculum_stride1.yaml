# Figure 3's sweep as it ran until session 14, with conv2 stride 1 (it moved to stride 2, the
# network of figure 2; docs/studies.md). Its 60 jobs are those shipped as
# results/paper/curriculum.* until session 14, now results/study/curriculum_stride1.* (the
# same ids).
experiment: ../experiments/curriculum.yaml
axes:
  schedule:
    - label: curriculum
      set: {}
    - label: scratch_2
      set: { curriculum: [{ level: 2, steps: 1000000 }] }
    - label: scratch_3
      set: { curriculum: [{ level: 3, steps: 1000000 }] }
  channels: [LA, LAG, LAT, LAGT]
seeds: [1, 2, 3, 4, 5]
default_profile: study
profiles:
  study: { steps_scale: 1.0, set: { learner.network.conv2_stride: 1 } }
