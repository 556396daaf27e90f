seed: 0
device: cpu
num_threads: 1
classifier_by_name: {}
apply_env_paper: false
resume: true
collector:
  num_envs: 10
  frames_per_batch: 1000
  total_frames: 1000000
  init_random_frames: 1000
replay_buffer:
  size: 500000
network:
  hidden_sizes:
  - 128
  - 128
  encoding: fourier
  fourier:
    num_features: 32
    sigma: 1.0
    dims: null
    learnable: false
    seed: 0
  critic_layer_norm: false
optim:
  batch_size: 256
  utd_ratio: 1.0
  lr: 0.0003
  gamma: 0.99
  tau: 0.005
  alpha_init: 1.0
  target_entropy: auto
eval:
  every_epochs: 5
  num_episodes: 3
  picture_resolution: 50
  pictures: true
checkpoint:
  every_epochs: 10
  snapshot_epochs:
  - 10
  - 50
  - 150
  - 300
env:
  name: zigzag_maze
  kind: point_maze
  layout: zigzag
  shuffled_grid: false
  shuffle_seed: 0
  hidden_rewards: false
  max_episode_steps: 100
  num_goal_examples: 150
  classifier_keys:
  - observation
  paper:
    meta_nml:
      hidden_sizes:
      - 2048
      - 2048
      lambda_dist: 0.5
      k_query: 1.0
      num_query_points: 128
      queries_from: negatives
      inner_lr: 0.01
      encoding: none
      num_pool_negatives: 1024
      negatives_per_fit: 1024
      outer_batch_size: null
    mle:
      fit_steps: 2
      mixup_alpha: 1.0
      weight_decay: 0.005
    dynamical_distance:
      steps_per_train: 2
      train_every: 64
classifier:
  name: meta_nml
  hidden_sizes:
  - 512
  - 512
  lambda_dist: 0.5
  k_query: 1.0
  inner_lr: 0.1
  outer_lr: 0.001
  adapt_steps: 1
  adaptation_batch_size: 64
  outer_batch_size: 64
  adaptation_mode: shared
  first_order: false
  num_query_points: 128
  num_pool_positives: 1024
  num_pool_negatives: 4096
  tasks_per_step: 16
  queries_from: both
  encoding: fourier
  fourier:
    num_features: 32
    sigma: 1.0
    seed: 0
  every_epochs: 1
  fit_steps: 16
  initial_fit_steps: 160
  negatives_per_fit: 4096
baseline:
  name: mural
  reward: classifier
  reward_placement: refresh
  reward_type: prob
  score: state
  reward_scale: 1.0
  reward_shift: 0.0
  reward_cache: null
  count_bonus: null
  rnd: null
logger:
  backend: csv
