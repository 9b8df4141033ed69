# The EMPS benchmark's estimation record (Janot, Gautier, Brunot 2019): a real prismatic axis in closed
# loop. Variables and controller: ../shared/data/emps/README.md. Paths resolve against the project root.
kind: file
name: emps
path: ../shared/data/emps/DATA_EMPS.mat
time: t
time_unit: s
position: qm               # motor encoder, load side
position_unit: m
velocity: ""
velocity_unit: m/s
force: ""                  # the force is drive * drive_gain
force_unit: N
drive: vir                 # controller output, V
drive_gain: gtau           # N/V, the file's variable
reference: qg              # position reference
reference_kind: position
disturbance: ""            # none in DATA_EMPS; a variable name adds it to the controller's output
disturbance_scale: 1.0     # N per disturbance unit
controller:
  kind: emps_cascade       # vir = kv (kp (qg - qm) - dq), dq the backward difference of the 2-tap average
  kp: kp                   # 1/s, the file's variable
  kv: kv                   # V/(m/s), the file's variable
  saturation: 10.0         # V
velocity_estimate: zero_phase  # 4th-order Butterworth filtfilt, central differences (controller: what it saw)
velocity_cutoff_hz: 100.0
split: heldout             # the last heldout_fraction is never fitted | all: score the whole file
heldout_fraction: 0.2
validation_fraction: 0.2   # of the training span: the fit's validation part (selection rules)
segment_s: 1.0             # s per training window
warmup_s: 0.1              # s before each window: the friction state runs, no cost (Records.start)
