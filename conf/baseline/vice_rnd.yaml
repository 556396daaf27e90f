# @package _global_
# VICE + RND: logit f(s_t) + scale * normalised RND error of s_t; target and predictor (256, 256) -> 512 (Table 3),
# target weights ~ N(0, 0.1), predictor trained on every SAC batch with Adam 1e-4 (notes §3.3).
defaults:
  - override /classifier: mle
baseline:
  name: vice_rnd
  reward: classifier
  reward_placement: replay_buffer
  reward_type: logit
  score: state
  reward_scale: 1.0
  reward_shift: 0.0                 # added before the scale (classifier rewards only); see ClassifierRewardTransform
  count_bonus: null
  rnd:
    hidden_sizes: [256, 256]
    out_features: 512
    target_init_std: 0.1
    lr: 1.0e-4
    scale: 1.0           # appendix "RND reward scale" (bold 1, 5 on Door)
