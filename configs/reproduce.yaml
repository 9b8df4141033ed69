# python scripts/reproduce.py : train both networks, compensate, print the tables.
defaults:
  - plant: table1
  - sensors: paper
  - controller: paper
  - model: mbnn
  - optim: lm
  - region@start_region: start
  - region@reverse_region: reverse
  - evaluation@_here_: paper
  - _self_

max_epochs: null       # caps both regions' epochs (null: each region's own, set below)
start_region:
  max_epochs: 60
  min_epochs: 30       # train on past the threshold (met at epoch 1): measured, the closed loop gains 0.3-0.5 points (README)
reverse_region:
  max_epochs: 60       # a cap: the reversal network meets its threshold at epoch 16 (README)
seed: 0
device: cpu
patience: 20
min_rel_improvement: 0.01
tensorboard: true
threads: null          # torch intra-op threads (null: a SLURM job's cpus_per_task, else torch's default; a joblib worker gets cores / n_jobs)
plots: true

hydra:
  run:
    dir: outputs/reproduce/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/reproduce/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
