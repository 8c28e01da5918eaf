# Does the learner need the teacher to stay on the goal? The paper's teacher stays there (a
# beacon); here it also leaves the board on arrival, or leaves and walks at half speed. And
# does the learner need to see the walls (LAT against AT)? docs/your-experiment.md runs it.
experiment: ../../experiments/examples/teacher_leaves.yaml
axes:
  teacher:
    - { label: stays, set: { teacher.at_goal: stay } }
    - { label: leaves, set: { teacher.at_goal: vanish } }
    - { label: leaves_slowly, set: { teacher.at_goal: vanish, teacher.every: 2 } }
  channels: [LAT, AT]
seeds: [1, 2, 3]
default_profile: quick
profiles:
  # A few seconds a job, for the tests: it runs, it does not learn.
  tiny: { steps_scale: 0.02, seeds: [1], set: { evaluation.episodes: 10 } }
  quick: { steps_scale: 1.0 }
