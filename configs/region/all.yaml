# region=all (RegionConfig.preset("all")): a recorded log's whole training span in data.segment_s windows
# (data=emps or data=log; it draws no commands). The schema, with the types, the validation and what no region
# file sets (n_train, n_heldout, min_epochs, seed): lugre_torch.learning.records.RegionConfig.
name: all                     # the command family: start | reverse | all
duration: 1.0                 # s
amplitude_mm_s: null          # commands only
rate: null                    # start only
frequency_hz: null            # reverse only
window: all                   # the cost window starts at sample 0
threshold: 0.01               # (mm/s)^2: training stops when E < threshold
nominal_sensor: none          # v_n compared with v_meas as it is (eq 25)
# the budget only: the validation rule (TrainConfig.select_patience: 10 epochs without a better closed-loop
# validation score) stops a log's training first (DATA_EMPS: at epoch 102, its best 92; docs/recorded-data.md)
max_epochs: 200
