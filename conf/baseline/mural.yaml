# @package _global_
# MURAL: reward = p_NML(success | s_t) from the meta-NML classifier (reward_type prob, score state: the authors').
# Default placement: every sampled SAC batch is relabelled with the current classifier ("replay_buffer").
# The authors froze each reward at collection time ("collector": a postproc labelling the epoch's transitions in one
# batched call); with a 500k buffer the stale early rewards (the first 2000 from an untrained network) inflate Q
# near the start and the agent stops exploring -- see docs/results.md ("stale vs relabelled rewards").
defaults:
  - override /classifier: meta_nml
baseline:
  name: mural
  reward: classifier                # classifier | distance | env
  reward_placement: replay_buffer   # replay_buffer | refresh (same rewards, cheaper) | collector (the authors)
  reward_type: prob                 # prob | log_prob | logit
  score: state                      # state (s_t, the authors) | next_state
  reward_scale: 1.0
  count_bonus: null
  rnd: null
