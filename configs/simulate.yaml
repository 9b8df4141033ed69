# python scripts/simulate.py [command.name=sin_0.4pi] [compensator=oracle] [plant.true.J=6] ...
# python scripts/simulate.py compensator=mbnn start_checkpoint=PATH reverse_checkpoint=PATH [blend=time|state]
defaults:
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_

command:
  name: sin_pi          # start | sine | sin_pi | sin_0.4pi | sin_2pi
  duration: 2.5         # s
  amplitude_mm_s: null  # for start / sine
  rate: null            # 1/s, for start (eq 42)
  frequency_hz: null    # for sine
  start_time: 0.0       # s
compensator: none       # none | coulomb | static | nominal_observer | oracle | oracle_lead | mbnn
start_checkpoint: ""    # compensator=mbnn: checkpoint.pt of a region=start training run
reverse_checkpoint: ""  # compensator=mbnn: checkpoint.pt of a region=reverse training run
blend: time             # compensator=mbnn: time (eqs 39-40) | state | start | reverse (that network alone)
blending:               # compensator=mbnn: the values of evaluation/paper.yaml's blend (compensate.py's)
  t1: 0.4
  t2: 0.6
  exit_velocity: null
  standstill_velocity: 1.0e-4
  rearm_time: 0.5
  blend_time: null
  estimate_limit_fs: 3.0
plot: true

hydra:
  run:
    dir: outputs/simulate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/simulate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
