# A log of your own with no config file of yours: the file, its columns, units and gains as overrides, e.g.
#   python scripts/train.py data=log region=all data.path=my.csv data.time=t data.time_unit=ms \
#     data.position=x data.position_unit=mm data.drive=u data.drive_gain=35.15 data.reference=x_ref \
#     data.controller.kp=160.18 data.controller.kv=243.45
# (then scripts/evaluate.py checkpoint=... data=log with the same data.* overrides). Every key and its default:
# lugre_torch.learning.data.DataConfig, the table in docs/recorded-data.md. A .csv has a header row naming its
# columns; its gains are numbers (a .mat or .npz may name a scalar variable instead). A relative data.path is
# looked up in the working directory first, then the project root.
kind: file
name: log
path: ""                   # data.path=...: .csv (header row), .npz or .mat
position: ""               # data.position=COLUMN (the encoder position), or data.velocity=COLUMN
drive: ""                  # data.drive=COLUMN with data.drive_gain=N_PER_UNIT, or data.force=COLUMN in data.force_unit
reference: ""              # data.reference=COLUMN: the position controller's reference (data.reference_kind)
controller:                # the record's controller, re-run in closed loop: vir = kv (kp (ref - q) - dq)
  kind: emps_cascade
  kp: "kp"                 # data.controller.kp=NUMBER (1/s), or a scalar variable's name
  kv: "kv"                 # data.controller.kv=NUMBER (drive unit per m/s), or a scalar variable's name
  saturation: 10.0         # data.controller.saturation=NUMBER: the drive's limit, drive units
