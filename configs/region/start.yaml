# Motion-start command set, eq 42: v = a (1 - exp(-m t)).
name: start
n_train: 16
n_heldout: 4
duration: 1.0                 # s per command
amplitude_mm_s: [25.0, 40.0]  # a
rate: [2.0, 9.0]              # m, 1/s
frequency_hz: [0.5, 5.0]      # unused here
window: all                   # the cost covers the whole record
threshold: 0.01               # (mm/s)^2, the paper's stop value
max_epochs: 200
min_epochs: 0                 # epochs before the threshold or the plateau rule may stop (0: the paper's rule)
nominal_sensor: none          # none: v_n itself (eq 25) | alpha_beta: v_n as the stage's alpha-beta filter sees it
seed: 0
