# Hydra's settings of every script: each primary config's defaults list includes it (- hydra/default).
# The run directory is outputs/<script>/<time>/ (train.yaml and evaluate.yaml put the region's or the log's
# name in between), a sweep's (-m) multirun/<script>/<time>/<job number>/; the scripts do not chdir.
callbacks:
  failed_jobs:  # a sweep (-m) reports its failed jobs, then exits non-zero (lugre_torch/cli/sweep.py)
    _target_: lugre_torch.cli.sweep.FailedJobs
  keep_run_dir:  # a run refused in an existing directory leaves it as it was (lugre_torch/cli/config.py)
    _target_: lugre_torch.cli.config.KeepRunDir
run:
  dir: outputs/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: multirun/${hydra.job.name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
