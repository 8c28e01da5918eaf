# Appendix: a teacher going to the opposite site, against the ordinary teacher and no teacher.
experiment: ../experiments/opposite_teacher.yaml
axes:
  teacher:
    - label: opposite
      set: { teacher.goal: opposite }
    - label: same
      set: { teacher.goal: same }
  channels: [LA, LAT]
seeds: [1, 2, 3]
default_profile: quick
profiles:
  quick: { steps_scale: 0.25, set: { learner.numerics: portable } }
  paper: { steps_scale: 1.0, seeds: [1, 2, 3, 4, 5], set: { learner.numerics: portable } }
