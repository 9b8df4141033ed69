# python scripts/benchmark.py [device=cuda] [batch=64] [repeats=11] ...
# Figures (benchmark.json in the run directory): closed_loop_realtime_factor,
# closed_loop_realtime_factor_batch<batch>, train_step_speedup ('step' / 'scan'),
# train_samples_per_s; every one a ratio of the recorded median timings.
defaults:
  - plant: table1
  - sensors: paper
  - controller: paper
  - _self_

command:              # the closed-loop experiment, no compensation
  name: sin_pi        # 40 sin(pi t) mm/s
  duration: 2.5       # s
  amplitude_mm_s: null
  rate: null
  frequency_hz: null
  start_time: 0.0
repeats: 7            # timed single experiments (after one untimed JIT warm-up)
batch: 256            # experiments in one batched call
batch_repeats: 5      # timed batched calls (after two untimed warm-ups)
train_commands: 16    # records of the training step
train_steps: 4000     # samples per record (2 s at dt = 5e-4 s)
scan_repeats: 30      # timed fast-path ('scan') steps, after one untimed, spread over the rounds
step_repeats: 5       # rounds: half a share of the 'scan' steps, one step-by-step ('step') step (seconds), the other half
device: cpu           # torch device of the training step: cpu | cuda
threads: null         # torch intra-op threads; null: torch's default (all cores)
seed: 0               # model initialization and command sampling
recorded: true        # recorded-data figures: recorded_train_samples_per_s, recorded_train_linearity, evaluate_realtime_factor
recorded_samples: 100000  # samples of the 1 kHz log of one training step
evaluate_samples: 5000    # samples of the closed-loop re-run (5 s at 1 kHz)
recorded_repeats: 3       # timed runs of each

hydra:
  run:
    dir: outputs/benchmark/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/benchmark/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
