# No learned reward model (SAC on the env's own reward: baseline=sac_sparse).
name: none
