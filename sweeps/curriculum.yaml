# Figure 3: global view, LSTM-32; curriculum 1 -> 2 -> 3 against from-scratch on levels 2 and 3.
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
default_profile: quick
profiles:
  # global_view's scale: the curriculum jobs then copy its finished level 1 (sweep::reuse).
  quick: { steps_scale: 0.25, set: { learner.numerics: portable } }
  paper: { steps_scale: 1.0, seeds: [1, 2, 3, 4, 5] }
