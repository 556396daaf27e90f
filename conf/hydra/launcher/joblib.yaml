# @package hydra.launcher
# Local parallel jobs (hydra-joblib-launcher, `pip install -e ".[sweeps]"`): one process per job, n_jobs at a time.
#   python sota-implementations/mural/mural.py -m hydra/launcher=joblib seed=0,1 num_threads=1
# Give each job num_threads=1 on a small CPU (n_jobs runs share the cores). A job that raises is reported and the
# others finish (see docs/sweeps.md).
_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2
backend: null
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
