# The EMPS benchmark's estimation record (Janot, Gautier, Brunot 2019): a real prismatic axis in closed
# loop (variables and controller: ../shared/data/emps/README.md). A data file config names what differs
# from the schema's defaults (lugre_torch.learning.data.DataConfig: time 't' in s, SI units, the
# zero-phase velocity at 100 Hz, the last 20 % held out, 1 s windows); copy it for a log of your own.
# The path resolves against the project root; override with data.path=...
kind: file
name: emps
path: ../shared/data/emps/DATA_EMPS.mat
position: qm               # motor encoder, load side, m
drive: vir                 # controller output, V; the force is drive * drive_gain
drive_gain: gtau           # N/V, the file's variable (35.15)
reference: qg              # the position controller's reference, m
# A known disturbance (none in DATA_EMPS): data.disturbance=NAME data.disturbance_scale=N_PER_UNIT. Is it already
# in the recorded drive? disturbance_in_drive: false (the default) means the drive is the controller's output and
# the applied force is gtau * vir + scale * d; true means vir already holds it (the benchmark's test record: vir
# jumps by the pulse at every edge), so the force is gtau * vir alone. Either way the re-run adds scale * d to its
# own controller's output. To tell: learning.data.drive_disturbance_share(log) is ~1 for true, ~0 for false
# (the recorded vir minus the controller's formula, regressed on d; docs/recorded-data.md).
disturbance_in_drive: false
controller:                # vir = kv (kp (qg - qm) - dq), dq the backward difference of the 2-tap average of qm
  kind: emps_cascade
  kp: kp                   # 1/s, the file's variable
  kv: kv                   # V/(m/s), the file's variable
  saturation: 10.0         # V
# The model is chosen on this log by code (experiments/train.py, train_candidates_folds): blocked cross-validation
# over data.folds contiguous folds of the training span (never the held-out span). Each candidate (model.* fields
# over the model config; anchors: data.anchors) is trained on the other folds' windows, the folds in lockstep, and
# scored by the record's closed loop over each fold's windows, each window by ln(its cost / the identified analytic
# LuGre's); the folds stop together select_patience epochs after their mean score's best. Its epoch is the fewest
# that no other epoch beats beyond the 95 % interval of the paired per-window difference, and the candidate is the
# first listed (simplest first) that no other beats beyond that interval. The chosen one is retrained on the whole training
# span for its epochs. The candidates: the velocity-input MBNN (the paper's inputs), and the MBNN whose additive
# net a_nn also reads the direction and the encoder position over the 0.25 m stroke (the force along the ball
# screw: docs/recorded-data.md), with a_nn's hidden layer at 10 and at 20 neurons (the hidden size is the folds'
# choice; more neurons were not listed: each 20-neuron candidate costs ~110 s of the 5-minute budget). All keep the least-squares J, B (identify_plant: false): on the 3 folds the
# prior with the re-identified plant scored 0.08302 against the least-squares plant's 0.08348 (mm/s)^2, a
# difference of -0.0005 +- 0.076 (inside its interval), so the simpler plant (no joint fit of J, B) stands.
# The prior's sigma0 is chosen the same way before the candidates (model.identify_sigma0, true by default, lets
# the rule choose): the nominal Fc / 10 um unless the identified sigma0's analytic LuGre scores lower over the
# folds' validation windows beyond the paired interval. On DATA_EMPS the identified one scores +0.12 +- 0.135
# (ln of window cost) and scatters from 1e4 to 4e8 N/m from fold to fold, so the nominal is kept.
# data.model_candidates=[] trains the model config alone (its epoch still chosen by the folds); data.folds=0: the
# last data.validation_fraction of the training span's windows as the one validation part (its best epoch), no folds.
folds: 3
# data.correction_span (the schema's default, 1): the residual MBNN's correction holds up to the training span's
# peak speed and fades to the identified LuGre by twice it, so the friction past the record's speeds is that
# LuGre's (docs/recorded-data.md, item 8); 0: the nets' correction at every speed
# data.rest_counts (the schema's default, 1): below one encoder count per sample (0.05 mm/s here) the varphi net's
# correction is off, and varphi is kept at or below 1, so the bristle state holds at rest (item 10); 0: neither
model_candidates:
  - {identify_plant: false}
  - {identify_plant: false, inputs: [direction, position], x_scale: 0.25}
  - {identify_plant: false, inputs: [direction, position], x_scale: 0.25, hidden_additive: 20}
