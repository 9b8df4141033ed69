# python scripts/compensate.py start_checkpoint=PATH reverse_checkpoint=PATH [blend.default=state] [plant=realistic]
# The values (blend, the evaluation cases of Tables 2-5, the encoder phases, robustness) are the schema's:
# lugre_torch.experiments.compensate.CompensateConfig.
defaults:
  - compensate_schema
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_

hydra:
  run:
    dir: outputs/compensate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/compensate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
