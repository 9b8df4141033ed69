# python scripts/compensate.py start_checkpoint=PATH reverse_checkpoint=PATH [blend.default=state] [plant=realistic]
# The values (blend, the evaluation cases of Tables 2-5, the encoder phases, robustness) are the schema's:
# lugre_torch.experiments.compensate.CompensateConfig.
defaults:
  - compensate_schema
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_

hydra:
  callbacks:
    failed_jobs:  # a sweep (-m) reports its failed jobs, then exits non-zero (experiments/sweep.py)
      _target_: lugre_torch.experiments.sweep.FailedJobs
    keep_run_dir:  # a run refused in an existing directory leaves it as it was (experiments/config.py)
      _target_: lugre_torch.experiments.config.KeepRunDir
  run:
    dir: outputs/compensate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/compensate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
