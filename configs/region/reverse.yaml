# Velocity-reversal command set: v = A sin(2 pi f t).
name: reverse
n_train: 16
n_heldout: 4
duration: 1.5                 # s per command (one reversal even at 0.5 Hz: at 1 s)
amplitude_mm_s: [30.0, 40.0]  # A
rate: [2.0, 9.0]              # unused here
frequency_hz: [0.5, 5.0]      # f
window: after_measured_peak   # the cost starts at the stage's first velocity peak (after_first_peak: the command's; all)
threshold: 0.02               # (mm/s)^2, the paper's stop value
max_epochs: 200
min_epochs: 0                 # epochs before the threshold or the plateau rule may stop (0: the paper's rule)
nominal_sensor: alpha_beta    # v_n as the stage's alpha-beta filter sees it (none: v_n itself, eq 25); measured better on every reversal cell (README)
seed: 0
