# python scripts/compensate.py start_checkpoint=PATH reverse_checkpoint=PATH
defaults:
  - plant: table1
  - sensors: paper
  - controller: paper
  - evaluation@_here_: paper
  - _self_

start_checkpoint: ""     # checkpoint.pt of a region=start training run
reverse_checkpoint: ""   # checkpoint.pt of a region=reverse training run
plots: true

hydra:
  run:
    dir: outputs/compensate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/compensate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
