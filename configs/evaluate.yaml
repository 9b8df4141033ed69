# python scripts/evaluate.py checkpoint=PATH data=emps [data.path=OTHER] [data.split=all]
#   [data.disturbance=NAME data.disturbance_scale=N_PER_UNIT [data.disturbance_in_drive=true]]
#   [idim.order=4 idim.cutoff_hz=100 idim.decimation=10]   (the benchmark's IDIM recipe of idim_force_error_pct)
# data=log takes a log of your own by overrides alone (configs/data/log.yaml).
# The values are the schema's (lugre_torch.experiments.evaluate.EvaluateConfig); data= names a log's file config.
defaults:
  - evaluate_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - data: emps
  - _self_

hydra: {run: {dir: "outputs/evaluate/${data.name}/${now:%Y-%m-%d_%H-%M-%S}"}}  # outputs/evaluate/<log>/<time>/
