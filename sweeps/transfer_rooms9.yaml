# Zero-shot transfer of local-view LAT and LAGT learners to rooms9, with and without the teacher.
experiment: ../experiments/transfer_rooms9.yaml
axes:
  channels: [LAT, LAGT]
seeds: [1, 2, 3]
default_profile: quick
profiles:
  # local_view's scale: these jobs then copy its four finished levels (sweep::reuse).
  quick: { steps_scale: 0.25, set: { learner.numerics: portable } }
  paper: { steps_scale: 1.0, seeds: [1, 2, 3, 4, 5] }
