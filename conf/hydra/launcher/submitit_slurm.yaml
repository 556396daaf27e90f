# @package hydra.launcher
# One Slurm job per sweep point (hydra-submitit-launcher, `pip install -e ".[sweeps]"`):
#   python sota-implementations/mural/mural.py -m hydra/launcher=submitit_slurm hydra.launcher.partition=<p> \
#       preset=paper device=cuda seed=0,1,2 classifier.lambda_dist=0.5,1
# Jobs are independent Slurm jobs: one that fails or times out does not stop the others. Resume a preempted
# job with resume=true and its hydra.run.dir (checkpoints are atomic).
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 720
cpus_per_task: 4
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 0
additional_parameters: {}
array_parallelism: 256
setup: null
