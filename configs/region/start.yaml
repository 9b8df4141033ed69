# region=start (RegionConfig.preset("start")): the motion starts of eq 42, v = a (1 - exp(-m t)), a and m drawn
# uniformly from their ranges; the cost over the whole record. The schema, with the types, the validation and
# what no region file sets (n_train, n_heldout, min_epochs, seed): lugre_torch.learning.records.RegionConfig.
name: start                   # the command family: start | reverse | all
duration: 1.0                 # s per command
amplitude_mm_s: [25.0, 40.0]  # mm/s, eq 42's a
rate: [2.0, 9.0]              # 1/s, eq 42's m
frequency_hz: null            # reverse only
window: all                   # the cost window starts at sample 0
threshold: 0.01               # (mm/s)^2, the paper's: training stops when E < threshold
nominal_sensor: none          # v_n compared with v_meas as it is (the paper's eq 25)
max_epochs: 200
