# Figure 4: local view, curriculum over levels 0-3, the four variants.
experiment: ../experiments/local_view.yaml
axes:
  channels: [LA, LAG, LAT, LAGT]
seeds: [1, 2, 3]
default_profile: quick
profiles:
  quick: { steps_scale: 0.25, set: { learner.numerics: portable } }
  paper: { steps_scale: 1.0, seeds: [1, 2, 3, 4, 5] }
