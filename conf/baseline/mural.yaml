# @package _global_
# MURAL: reward = p_NML(success | s_t) from the meta-NML classifier (reward_type prob, score state: the authors').
# Default placement "refresh": SAC always trains on rewards of the current classifier -- new transitions are
# labelled when collected and the whole buffer is relabelled after each meta-NML update (the only time the
# classifier changes); "replay_buffer" relabels every sampled batch instead (same rewards, ~3x slower epochs here).
# The authors froze each reward at collection time ("collector"); with a 500k buffer the stale early rewards (the
# first 2000 from an untrained network) inflate Q near the start -- docs/experiments/zigzag-history.md.
defaults:
  - override /classifier: meta_nml
baseline:
  name: mural
  reward: classifier                # classifier | distance | env
  reward_placement: refresh         # refresh | replay_buffer (per batch, same rewards) | collector (the authors)
  reward_type: prob                 # prob | log_prob | logit
  score: state                      # state (s_t, the authors) | next_state
  reward_scale: 1.0
  reward_shift: 0.0                 # added before the scale (classifier rewards only); see ClassifierRewardTransform
  reward_cache: auto                # bins: read the reward from a grid rebuilt after each classifier update
                                    # (labelling cost flat in the buffer size; benchmarks/bench_epoch.py); auto:
                                    # 64 on the 2-D point mazes, null (exact labels) elsewhere and with preset=paper
  count_bonus: null
  rnd: null
