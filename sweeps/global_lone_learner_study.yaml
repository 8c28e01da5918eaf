# The lone-learner study on the global view. With LSTM-32 on level 1 the lone learner (LA)
# stays at the uniform policy for the whole 1M steps in every seed of figure 2 (paper profile),
# and so, in some seeds, does a learner that sees the goal (LAGT seed 3 here and in the
# curriculum sweep): an optimisation that does not start, not a lack of signal. The local
# view's lone learner learns. Which one change lets it start? Each setting changes one thing
# from the defaults (t_max 5, learning rate 7e-4, beta 0.001, conv2 stride 1). Seeds 1 and 3:
# LAGT learns in seed 1 and not in seed 3 with the defaults. The defaults' own jobs are those
# of sweeps/global_view.yaml as it was then (memory 32, conv2 stride 1, the same ids), shipped
# in results/study/global_view_stride1.*. The study's settings are changes from stride 1, so its
# profile pins stride 1, which figure 2's experiment no longer has.
# Results: docs/studies.md, sections 2 and 3.
experiment: ../experiments/global_view.yaml
axes:
  setting:
    - label: lr_2e-3
      set: { learner.learning_rate: 0.002 }
    - label: t_max_20
      set: { learner.t_max: 20 }
    - label: conv2_stride_2
      set: { learner.network.conv2_stride: 2 }
    - label: t_max_20_conv2_stride_2
      set: { learner.t_max: 20, learner.network.conv2_stride: 2 }
  channels: [LA, LAGT]
seeds: [1, 3]
default_profile: study
profiles:
  study: { steps_scale: 1.0, set: { learner.memory: 32, learner.network.conv2_stride: 1 } }
