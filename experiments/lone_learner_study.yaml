# The lone-learner study (issue: the paper's claims as the paper states them): local view,
# level 0 only, LSTM-32. Its sweep (sweeps/lone_learner_study.yaml) varies the update's
# hyper-parameters to find why a goal-blind learner alone (LA) stayed at a uniform policy for
# about 300k steps, and picks one setting for every variant.
view: local
local_radius: 3
channels: LA
curriculum:
  - { level: 0, steps: 400000 }
learner:
  # The settings before the study, written out so the study keeps its meaning as defaults move.
  num_envs: 16
  t_max: 20
  beta: 0.01
  memory: 32
evaluation: { every: 100000, episodes: 100 }
recorded_episodes: 0
