# python scripts/evaluate.py checkpoint=PATH data=emps [data.path=OTHER] [data.split=all]
#   [data.disturbance=NAME data.disturbance_scale=N_PER_UNIT]
defaults:
  - data: emps
  - _self_

checkpoint: ""           # checkpoint.pt of a `scripts/train.py data=... region=all` run
reverse_checkpoint: ""   # the start/reversal blend: not implemented for recorded logs (error if set)
plots: true

hydra:
  run:
    dir: outputs/evaluate/${data.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
