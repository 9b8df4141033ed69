# python scripts/compensate.py start_checkpoint=PATH reverse_checkpoint=PATH [blend.default=state] [plant=realistic]
# The values (blend, the evaluation cases of Tables 2-5, the encoder phases, robustness) are the schema's:
# lugre_torch.experiments.compensate.CompensateConfig.
defaults:
  - compensate_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_
