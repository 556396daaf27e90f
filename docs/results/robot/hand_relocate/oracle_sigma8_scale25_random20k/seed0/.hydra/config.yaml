seed: 0
device: cpu
num_threads: 1
resume: false
plugins: []
collector:
  num_envs: 10
  frames_per_batch: 1000
  total_frames: 150000
  init_random_frames: 20000
replay_buffer:
  size: 500000
network:
  hidden_sizes:
  - 128
  - 128
  encoding: fourier
  fourier:
    num_features: 32
    sigma: 8.0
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
  name: hand_relocate
  kind: task
  task: hand_relocate
  max_episode_steps: 200
  num_goal_examples: 150
  classifier_keys:
  - object_pos
  distance_key: goal_distance
classifier:
  name: none
baseline:
  name: oracle
  reward: oracle
  reward_placement: collector
  reward_type: null
  score: next_state
  reward_scale: 25
  count_bonus: null
  rnd: null
logger:
  backend: csv
