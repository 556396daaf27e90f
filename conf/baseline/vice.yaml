# @package _global_
# VICE: the MLE success classifier (n_VICE steps per epoch, mixup, weight decay); reward = its logit f(s_t),
# recomputed on every sampled SAC batch with the current classifier (as the authors' in-graph reward).
defaults:
  - override /classifier: mle
baseline:
  name: vice
  reward: classifier
  reward_placement: replay_buffer
  reward_type: logit
  score: state
  reward_scale: 1.0
  reward_shift: 0.0                 # added before the scale (classifier rewards only); see ClassifierRewardTransform
  reward_cache: null                # bins: the classifier reward read from a grid (see mural.yaml)
  count_bonus: null
  rnd: null
