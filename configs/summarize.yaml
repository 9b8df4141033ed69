# python scripts/summarize.py DIR : sweep.csv, sweep.md, cost_vs_neurons.png, table_cells.png of a multirun dir.
# The values are the schema's: lugre_torch.experiments.summarize.SummarizeConfig.
defaults:
  - summarize_schema
  - _self_

hydra:
  callbacks:
    failed_jobs:  # a sweep (-m) reports its failed jobs, then exits non-zero (experiments/sweep.py)
      _target_: lugre_torch.experiments.sweep.FailedJobs
    keep_run_dir:  # a run refused in an existing directory leaves it as it was (experiments/config.py)
      _target_: lugre_torch.experiments.config.KeepRunDir
  run:
    dir: outputs/summarize/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
