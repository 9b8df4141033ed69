# python scripts/train.py region=start|reverse [data=emps region=all|reverse] [model.hidden=20] [optim=adam] [experiment=plain_nets]
#                         [resume=true hydra.run.dir=...]
# This file picks the group options, whose values are their files' (configs/plant/table1.yaml, region/start.yaml,
# optim/lm.yaml, ...), and the run directory; the rest are the schema's (lugre_torch.learning.fit.TrainConfig,
# registered by lugre_torch.cli.store).
defaults:
  - train_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - plant: table1
  - sensors: paper
  - controller: paper
  - model: mbnn
  - region: start
  - data: simulated
  - optim: lm
  - _self_
  - experiment: null

hydra: {run: {dir: "outputs/train/${region.name}/${now:%Y-%m-%d_%H-%M-%S}"}}  # outputs/train/<region>/<time>/
