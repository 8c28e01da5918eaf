# The opposite-teacher sweep as it ran until session 13, with conv2 stride 1 (it moved to
# stride 2 with figure 2; docs/studies.md). Its 20 jobs are those shipped as
# results/paper/opposite_teacher.* until session 13, now results/study/opposite_teacher_stride1.*
# (the same ids).
experiment: ../experiments/opposite_teacher.yaml
axes:
  teacher:
    - label: opposite
      set: { teacher.goal: opposite }
    - label: same
      set: { teacher.goal: same }
  channels: [LA, LAT]
seeds: [1, 2, 3, 4, 5]
default_profile: study
profiles:
  study: { steps_scale: 1.0, set: { learner.network.conv2_stride: 1 } }
