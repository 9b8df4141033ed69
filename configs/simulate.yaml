# python scripts/simulate.py [command.name=sin_0.4pi] [compensator=oracle] [plant.true.J=6] ...
# compensator=mbnn start_checkpoint=PATH reverse_checkpoint=PATH [blend.default=time|state|start|reverse] [blend.t1=...]
# The values are the schema's: lugre_torch.experiments.simulate.SimulateConfig.
defaults:
  - simulate_schema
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
    dir: outputs/simulate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/simulate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
