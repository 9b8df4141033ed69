# python scripts/benchmark.py [device=cuda] [batch=64] [repeats=11] ...
# Figures (benchmark.json in the run directory): closed_loop_realtime_factor,
# closed_loop_realtime_factor_batch<batch>, train_step_speedup ('step' / 'scan'),
# train_samples_per_s; every one a ratio of the recorded median timings.
# The values are the schema's: lugre_torch.experiments.benchmark.BenchmarkConfig.
defaults:
  - benchmark_schema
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
    dir: outputs/benchmark/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/benchmark/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
