# python scripts/evaluate.py checkpoint=PATH data=emps [data.path=OTHER] [data.split=all]
#   [data.disturbance=NAME data.disturbance_scale=N_PER_UNIT]
# The values are the schema's (lugre_torch.experiments.evaluate.EvaluateConfig); data= names a log's file config.
defaults:
  - evaluate_schema
  - data: emps
  - _self_

hydra:
  run:
    dir: outputs/evaluate/${data.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
