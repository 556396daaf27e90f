# Dexterous hand relocation on gymnasium-robotics Adroit (torchrl_mural.envs.robotics_tasks; docs/tasks.md): the
# policy sees the full state, the classifier the object position only (the paper's privileged classifier input).
name: hand_relocate
kind: task
task: hand_relocate
max_episode_steps: 200
num_goal_examples: 150
classifier_keys: [object_pos]
distance_key: goal_distance
paper:                          # no appendix values: the zigzag-maze ones, for preset=paper
  meta_nml:
    hidden_sizes: [2048, 2048]
    lambda_dist: 0.5
    k_query: 1.0
    num_query_points: 128
    queries_from: negatives
    inner_lr: 0.01                # the authors' inner step (our default 0.1: docs/deviations.md)
    encoding: none                # the paper: raw inputs
    num_pool_negatives: 1024
    negatives_per_fit: 1024
    outer_batch_size: null
  mle:
    fit_steps: 2
    mixup_alpha: 1.0
    weight_decay: 5.0e-3
  dynamical_distance:
    steps_per_train: 4
    train_every: 16
