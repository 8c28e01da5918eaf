# Figure 2: global view, level 1; LA, LAG (alone) against LAT, LAGT (with teacher), FF and LSTM-32.
experiment: ../experiments/global_view.yaml
axes:
  channels: [LA, LAG, LAT, LAGT]
  memory: [0, 32]
seeds: [1, 2, 3]
default_profile: quick
profiles:
  quick: { steps_scale: 0.25, set: { learner.numerics: portable } }
  paper: { steps_scale: 1.0, seeds: [1, 2, 3, 4, 5], set: { learner.numerics: portable } }
