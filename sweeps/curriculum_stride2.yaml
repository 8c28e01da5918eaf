# Figure 3's sweep (sweeps/curriculum.yaml) on conv2 stride 2, the network figure 2 moved to
# (experiments/global_view.yaml; the global stride study in reports/README.md). Figure 3 moves
# to it once all five seeds at the paper's scale are shipped here (results/study/
# curriculum_stride2.*, run a seed at a time with --seeds); until then figure 3 stays stride 1.
# Its jobs are those sweeps/curriculum.yaml will have with the stride in the experiment file
# (the same ids), so the switch copies them.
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
seeds: [1, 2, 3]
default_profile: study
profiles:
  quick: { steps_scale: 0.3, set: { learner.network.conv2_stride: 2 } }
  study: { steps_scale: 1.0, seeds: [1, 2, 3, 4, 5], set: { learner.network.conv2_stride: 2 } }
