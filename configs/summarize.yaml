# python scripts/summarize.py DIR : sweep.csv, sweep.md, cost_vs_neurons.png, table_cells.png of a multirun dir.
# The values are the schema's: lugre_torch.experiments.summarize.SummarizeConfig.
defaults:
  - summarize_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - _self_
