# python scripts/simulate.py [command.name=sin_0.4pi] [compensator=oracle] [plant.true.J=6] ...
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
compensator: none       # none | coulomb | static | nominal_observer | oracle | oracle_lead
plot: true

hydra:
  run:
    dir: outputs/simulate/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/simulate/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
