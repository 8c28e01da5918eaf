# Does the teacher still help when the other room is far away, and does it need to start
# beside the learner? Level 1 against the same two rooms joined by a corridor
# (levels/corridor.txt), with the teacher starting in the spawn room or anywhere on the floor.
# docs/your-experiment.md runs it.
experiment: ../../experiments/examples/corridor.yaml
axes:
  rooms:
    - { label: adjacent, set: { level: 1 } }
    - { label: far_apart, set: { level: { map: corridor } } }
  teacher:
    - { label: beside, set: { teacher.start: spawn_room } }
    - { label: anywhere, set: { teacher.start: anywhere } }
seeds: [1, 2, 3]
default_profile: quick
profiles:
  # A few seconds a job, for the tests: it runs, it does not learn.
  tiny: { steps_scale: 0.02, seeds: [1], set: { evaluation.episodes: 10 } }
  quick: { steps_scale: 1.0 }
