# region=reverse (RegionConfig.preset("reverse")): reversal sinusoids v = A sin(2 pi f t), A and f drawn
# uniformly from their ranges; 1.5 s records hold one reversal even at 0.5 Hz. The schema, with the types, the
# validation and what no region file sets (n_train, n_heldout, min_epochs, seed): lugre_torch.learning.records.RegionConfig.
name: reverse                 # the command family: start | reverse | all
duration: 1.5                 # s per command
amplitude_mm_s: [30.0, 40.0]  # mm/s, A
rate: null                    # start only
frequency_hz: [0.5, 5.0]      # Hz, f
window: after_measured_peak   # the cost from the stage's own first velocity peak (records.measured_peak)
threshold: 0.02               # (mm/s)^2, the paper's: training stops when E < threshold
# v_n as the stage's alpha-beta filter sees it: without, the threshold lies below the cost a learner that knew
# the plant exactly would score (docs/measurements.md)
nominal_sensor: alpha_beta
max_epochs: 200
