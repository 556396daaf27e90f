# @package _global_
# PRIVILEGED, FOR DIAGNOSIS ONLY -- not outcome-driven RL. SAC on r = -reward_scale * (ground-truth goal distance of
# s_t+1): the maze distance on the point mazes, the env's distance_key on the MuJoCo tasks. Same script, learner and
# evaluation as every method: the gate a learner configuration must pass before a learned-reward run is worth its CPU.
defaults:
  - override /classifier: none
baseline:
  name: oracle
  reward: oracle
  reward_placement: collector       # the ground truth is never stale: label once at collection
  reward_type: null
  score: next_state
  reward_scale: auto                # auto: the task's env.learner.oracle_reward_scale, else 0.25 (the mazes)
  count_bonus: null
  rnd: null
