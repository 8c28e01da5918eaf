# Teacher-masking curriculum to autonomy: after the local-view curriculum, a last level-3 stage
# hides the teacher with probability 0.25, 0.5, 0.75, 1.0 in quarters of the stage. Its
# evaluations report success with the teacher masked and shown. The learner sees the goal
# plane (LAGT): without it (LAT), a masked teacher leaves nothing to find the goal by but a blind
# tour, and the quick run stayed at 0.19 success masked against 0.95 shown.
view: local
channels: LAGT
curriculum:
  - { level: 0, steps: 1000000 }
  - { level: 1, steps: 1000000 }
  - { level: 2, steps: 1000000 }
  - { level: 3, steps: 1000000 }
  - { level: 3, steps: 1000000, masking: [0.25, 0.5, 0.75, 1.0] }
learner:
  num_envs: 16
  memory: 32
  learning_rate: 0.0007
evaluation: { every: 100000, episodes: 100 }
