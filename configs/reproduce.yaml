# python scripts/reproduce.py [plant=realistic] [model.hidden=20] [experiment=plain_nets] [training.rounds=2]:
# train both networks, choose the input lead, the epochs, the blend (and the rounds) on the closed-loop
# validation set (selection.*), then compensate and print Tables 2-5 with the chosen settings. The values
# (the two regions, the blend, the validation set and its candidates, the evaluation cases of Tables 2-5,
# the encoder phases, the robustness variants) are the schema's: lugre_torch.experiments.reproduce.ReproduceConfig.
defaults:
  - reproduce_schema
  - plant: table1
  - sensors: paper
  - controller: paper
  - model: mbnn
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
    dir: outputs/reproduce/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/reproduce/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
