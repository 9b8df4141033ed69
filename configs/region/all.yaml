# A recorded log's whole training span, cut into data.segment_s windows (needs a file data config).
name: all
n_train: 1                    # unused on a log
n_heldout: 1                  # unused on a log
duration: 1.0                 # unused on a log (data.segment_s)
amplitude_mm_s: [25.0, 40.0]  # unused
rate: [2.0, 9.0]              # unused
frequency_hz: [0.5, 5.0]      # unused
window: all
threshold: 0.01               # (mm/s)^2
max_epochs: 40
min_epochs: 0
nominal_sensor: none          # a log's velocity is the zero-phase estimate: no filter to model
seed: 0
