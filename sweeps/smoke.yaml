# Used by the tests: 4 jobs of a few seconds each.
experiment: ../experiments/smoke.yaml
axes:
  channels: [LA, LAT]
seeds: [1, 2]
