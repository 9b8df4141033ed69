# python scripts/export.py start_checkpoint=PATH reverse_checkpoint=PATH [blend=time|state|start|reverse]
# Writes lugre_mbnn.h, lugre_mbnn.c (C99, <math.h> only), lugre_mbnn.onnx and export.json.
defaults:
  - plant: table1       # dt, and the nominal friction behind the blend defaults (as compensate.py)
  - _self_

start_checkpoint: ""     # checkpoint.pt of a region=start training run
reverse_checkpoint: ""   # checkpoint.pt of a region=reverse training run
blend: time              # time (eqs 39-40) | state | start | reverse (that network alone)
blending:                # the values of evaluation/paper.yaml's blend (compensate.py's), so the export runs as it does
  t1: 0.4                # s, eqs 39-40
  t2: 0.6                # s
  exit_velocity: null    # m/s, state blend starts when |v_meas| exceeds it; null = nominal Stribeck exit (23 mm/s)
  standstill_velocity: 1.0e-4  # m/s
  rearm_time: 0.5        # s standing still before the state blend returns to the start network
  blend_time: null       # s, state-blend ramp; null = t2 - t1
  estimate_limit_fs: 3.0  # clip the estimate to +-3 nominal Fs (guards a net run outside its range); 0: off

hydra:
  run:
    dir: outputs/export/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
