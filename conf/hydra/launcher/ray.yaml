# @package hydra.launcher
# Jobs as Ray tasks (hydra-ray-launcher, `pip install -e ".[sweeps]"`), on a local Ray instance started by
# ray.init (address: null) or an existing cluster (address: auto, or ray://<head>:10001):
#   python sota-implementations/mural/mural.py -m hydra/launcher=ray seed=0,1 num_threads=1
# remote.num_cpus is what each job reserves: jobs run as far as the cluster's CPUs allow. A job that raises is
# reported and the others finish.
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:
    address: null
    num_cpus: null          # local instance: all cores
    include_dashboard: false
  remote:
    num_cpus: 1
