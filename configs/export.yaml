# python scripts/export.py start_checkpoint=PATH reverse_checkpoint=PATH [blend.default=time|state|start|reverse]
#                          [results=RUN_DIR] [blend.t1=...]     (the blend a reproduce run chose, unless given)
# python scripts/export.py checkpoint=PATH                     (one network alone, e.g. data=emps region=all)
# Writes lugre_mbnn.h, lugre_mbnn.c (C99, <math.h> only), lugre_mbnn.onnx and export.json.
# The values (blend.* as compensate.py's; blend.default, t1, t2 null: the chosen ones) are the schema's:
# lugre_torch.experiments.export.ExportConfig.
defaults:
  - export_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - plant: table1
  - _self_
