# python scripts/simulate.py [command.name=sin_0.4pi] [compensator=oracle] [plant.true.J=6] ...
# compensator=mbnn start_checkpoint=PATH reverse_checkpoint=PATH [blend.default=time|state|start|reverse] [blend.t1=...]
# The values are the schema's: lugre_torch.experiments.simulate.SimulateConfig.
defaults:
  - simulate_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_
