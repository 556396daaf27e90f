# The paper's Sawyer task on metaworld 3.1.1 (torchrl_mural.envs.metaworld_tasks; docs/tasks.md): fixed goal, the
# authors' observation, start and appendix success threshold. Success examples are made offline from goal states.
name: sawyer_pick
kind: task
task: sawyer_pick
max_episode_steps: 100
num_goal_examples: 150
classifier_keys: [observation]
distance_key: goal_distance
paper:                          # preset=paper: mle.fit_steps is the appendix's bold n_VICE for this task; the rest
                                # (no per-task values in the release) the zigzag-maze ones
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
