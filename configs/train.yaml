# python scripts/train.py region=start|reverse [data=emps region=all|reverse] [model.hidden=20] [optim=adam] [resume=true hydra.run.dir=...]
defaults:
  - plant: table1
  - sensors: paper
  - controller: paper
  - model: mbnn
  - region: start
  - data: simulated
  - optim: lm
  - _self_

seed: 0
device: cpu            # cpu | cuda | auto
method: scan           # scan (fast path) | loop | step (plain reference)
resume: false          # continue from checkpoint.pt in hydra.run.dir
checkpoint_every: 1    # epochs
patience: 20           # stop when E fell < 1 % over this many epochs (0: never)
min_rel_improvement: 0.01
tensorboard: true
objective: default    # paper (Fig. 5, eq 25) | closed_loop (a log re-run through its controller) | default

hydra:
  run:
    dir: outputs/train/${region.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
