# @package _global_
# VICE + count bonus: 0.25 * logit f(s_t) + 1/sqrt(count(s_t+1)) on a 50x50 grid over the classifier keys' box
# (appendix: classifier reward scale 0.25; the authors' Point2D count env, notes §3.2). Counts are updated when
# transitions enter the buffer and read at sampling time.
defaults:
  - override /classifier: mle
baseline:
  name: vice_count
  reward: classifier
  reward_placement: replay_buffer
  reward_type: logit
  score: state
  reward_scale: 0.25
  reward_shift: 0.0                 # added before the scale (classifier rewards only); see ClassifierRewardTransform
  count_bonus:
    bins: 50
    power: 0.5           # bonus = count ** -power
    scale: 1.0
  rnd: null
