# python scripts/convergence.py start_checkpoint=PATH reverse_checkpoint=PATH [reference.tolerance=0.001]
# The values (blend, the evaluation cases of Tables 2-5, the encoder phases, robustness) are the schema's:
# lugre_torch.experiments.convergence.ConvergenceConfig (the reference integration: reference.*).
defaults:
  - convergence_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_
