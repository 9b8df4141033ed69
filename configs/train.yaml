# python scripts/train.py region=start|reverse [data=emps region=all|reverse] [model.hidden=20] [optim=adam] [experiment=plain_nets]
#                         [resume=true hydra.run.dir=...]
# The values are the schema's (lugre_torch.learning.fit.TrainConfig, registered by
# lugre_torch.experiments.store); this file picks the group options and the run directory.
defaults:
  - train_schema
  - plant: table1
  - sensors: paper
  - controller: paper
  - model: mbnn
  - region: start
  - data: simulated
  - optim: lm
  - _self_
  - experiment: null

hydra:
  callbacks:
    failed_jobs:  # a sweep (-m) reports its failed jobs, then exits non-zero (experiments/sweep.py)
      _target_: lugre_torch.experiments.sweep.FailedJobs
    keep_run_dir:  # a run refused in an existing directory leaves it as it was (experiments/config.py)
      _target_: lugre_torch.experiments.config.KeepRunDir
  run:
    dir: outputs/train/${region.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
