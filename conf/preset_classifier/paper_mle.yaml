# @package classifier
# preset=paper with VICE's classifier (and the VICE part of vice_count / vice_rnd): appendix Table 4; n_VICE per task
# where the appendix gives one in bold (preset_env_classifier/paper_<env>_mle.yaml).
fit_steps: 2                  # n_VICE
mixup_alpha: 1.0
weight_decay: 5.0e-3
