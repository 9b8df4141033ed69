# python scripts/evaluate.py checkpoint=PATH data=emps [data.path=OTHER] [data.split=all]
#   [data.disturbance=NAME data.disturbance_scale=N_PER_UNIT [data.disturbance_in_drive=true]]
#   [idim.order=4 idim.cutoff_hz=100 idim.decimation=10]   (the benchmark's IDIM recipe of idim_force_error_pct)
# data=log takes a log of your own by overrides alone (configs/data/log.yaml).
# The values are the schema's (lugre_torch.experiments.evaluate.EvaluateConfig); data= names a log's file config.
defaults:
  - evaluate_schema
  - data: emps
  - _self_

hydra:
  callbacks:
    failed_jobs:  # a sweep (-m) reports its failed jobs, then exits non-zero (experiments/sweep.py)
      _target_: lugre_torch.experiments.sweep.FailedJobs
    keep_run_dir:  # a run refused in an existing directory leaves it as it was (experiments/config.py)
      _target_: lugre_torch.experiments.config.KeepRunDir
  run:
    dir: outputs/evaluate/${data.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
