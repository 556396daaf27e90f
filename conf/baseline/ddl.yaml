# @package _global_
# DDL (Hartikainen et al., 2019) given the true goal state g: reward = -d(s_t, g) with d a learned dynamical
# distance (classifier=dynamical_distance), relabelled on every SAC batch.
defaults:
  - override /classifier: dynamical_distance
baseline:
  name: ddl
  reward: distance
  reward_placement: replay_buffer
  reward_type: null
  score: state
  reward_scale: 1.0
  count_bonus: null
  rnd: null
