# The lone-learner study: which update settings let LA-LSTM leave the uniform policy on level 0
# of the local view within the level's budget, without making the other variants worse.
# Results: docs/studies.md, section 1.
experiment: ../experiments/lone_learner_study.yaml
axes:
  setting:
    - label: baseline
      set: {}
    - label: t_max_5
      set: { learner.t_max: 5 }
    - label: lr_2e-3
      set: { learner.learning_rate: 0.002 }
    - label: beta_1e-3
      set: { learner.beta: 0.001 }
    - label: clip_40
      set: { learner.max_grad_norm: 40.0 }
    - label: value_coef_0.25
      set: { learner.value_loss_coef: 0.25 }
    - label: t_max_5_clip_40
      set: { learner.t_max: 5, learner.max_grad_norm: 40.0 }
    - label: t_max_5_beta_1e-3
      set: { learner.t_max: 5, learner.beta: 0.001 }
  channels: [LA, LAT]
seeds: [1, 2]
default_profile: study
profiles:
  study: { steps_scale: 1.0 }
