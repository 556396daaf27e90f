backend: wandb
mode: offline
project: torchrl_mural
