seed: 2
device: cpu
num_threads: 1
resume: false
plugins: []
collector:
  num_envs: 10
  frames_per_batch: 1000
  total_frames: 500000
  init_random_frames: auto
replay_buffer:
  size: 500000
network:
  hidden_sizes:
  - 128
  - 128
  encoding: fourier
  fourier:
    num_features: 32
    sigma: auto
    dims: null
    learnable: false
    seed: 0
  critic_layer_norm: false
optim:
  loss: auto
  lean_twin_critics: false
  batch_size: 256
  utd_ratio: 1.0
  lr: 0.0003
  fused: false
  gamma: 0.99
  tau: 0.005
  alpha_init: 1.0
  target_entropy: auto
  crossq:
    batch_renorm_momentum: 0.01
    batch_renorm_warmup: 100000
    policy_delay: 3
    adam_beta1: 0.5
eval:
  every_epochs: 5
  num_episodes: 3
  picture_resolution: 50
  pictures: true
checkpoint:
  every_epochs: 10
  snapshot_epochs: []
env:
  name: shuffled_zigzag_maze
  kind: point_maze
  layout: zigzag
  shuffled_grid: true
  shuffle_seed: 0
  hidden_rewards: false
  max_episode_steps: 100
  goal_example_radius: 0.5
  num_goal_examples: 150
  classifier_keys:
  - observation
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
  adaptation_mode: auto
  query_draw: fixed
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
  negatives_cell_size: null
  negatives_cap_quantile: 0.5
baseline:
  name: mural
  reward: classifier
  reward_placement: refresh
  reward_type: prob
  score: state
  reward_scale: 1.0
  reward_shift: 0.0
  reward_cache: auto
  count_bonus: null
  rnd: null
logger:
  backend: csv
