# python scripts/convergence.py start_checkpoint=PATH reverse_checkpoint=PATH [reference.tolerance=0.001]
# The values (blend, the evaluation cases of Tables 2-5, the encoder phases, robustness) are the schema's:
# lugre_torch.experiments.convergence.ConvergenceConfig (the reference integration: reference.*).
defaults:
  - convergence_schema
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
    dir: outputs/convergence/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/convergence/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
