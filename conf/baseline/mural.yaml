# MURAL: reward = p_NML(success | s_t) from the classifier, computed once at collection time and stored
# (the authors' placement: a collector postproc, batched over the whole epoch's transitions).
name: mural
reward_placement: collector    # collector | replay_buffer
reward_type: prob              # prob | log_prob | logit
score: state                   # state (s_t, the authors) | next_state
reward_scale: 1.0
