# Figure 4: local view, curriculum over levels 0-3, the four variants.
experiment: ../experiments/local_view.yaml
axes:
  channels: [LA, LAG, LAT, LAGT]
seeds: [1, 2, 3]
default_profile: quick
profiles:
  quick: { steps_scale: 0.25 }
  # 4 seeds, not 5 as the other sweeps: what fitted session 8 on 2 cores (80 min); the
  # shipped results/paper/local_view.* are these. Seed 5 is the next run to add.
  paper: { steps_scale: 1.0, seeds: [1, 2, 3, 4] }
