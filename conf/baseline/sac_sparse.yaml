# @package _global_
# SAC on the env's ground-truth sparse reward (1 on success, else 0; the authors' {-1, 0} differs by a constant,
# which changes nothing without termination). No learned reward model.
defaults:
  - override /classifier: none
baseline:
  name: sac_sparse
  reward: env
  reward_placement: replay_buffer
  reward_type: null
  score: state
  reward_scale: 1.0
  count_bonus: null
  rnd: null
