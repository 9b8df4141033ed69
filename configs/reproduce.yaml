# python scripts/reproduce.py [plant=realistic] [model.hidden=20] [experiment=plain_nets] [training.rounds=2]:
# train both networks, choose the input lead, the epochs, the blend (and the rounds) on the closed-loop
# validation set (selection.*), then compensate and print Tables 2-5 with the chosen settings. The two
# trainings are train.py's: the same group options (their files: configs/region/start.yaml as start_region,
# region/reverse.yaml as reverse_region, plant/, optim/, model) and TrainConfig's settings, but for what this
# file says below. The other values (the blend, the validation set and its candidates, the evaluation cases of
# Tables 2-5, the encoder phases, the robustness variants) are the schema's:
# lugre_torch.experiments.reproduce.ReproduceConfig.
defaults:
  - reproduce_schema
  - hydra/default  # configs/hydra/default.yaml: callbacks, run and sweep directories
  - plant: table1
  - sensors: paper
  - controller: paper
  - model: mbnn
  - optim: lm
  - region@start_region: start
  - region@reverse_region: reverse
  - _self_
  - experiment: null

# the budgets of the two trainings (over the region files' max_epochs and the schema's min_epochs). With the
# selection (the default) each network trains to the largest of its epoch candidates (selection.start_epochs,
# reverse_epochs) and the validation set picks the epoch; with selection.enabled=false (the settings chosen by
# hand on Tables 2-5) the motion-start network trains 30 epochs past its threshold, the reversal network until
# its threshold, at most 60.
start_region:
  max_epochs: 60
  min_epochs: 30
reverse_region:
  max_epochs: 60
# the 'mbnn_inputs' variant of each plant (with mbnn_inputs=null; a plant not named here has none): on realistic
# the features of its effects (the ripple at the magnet pitch, the levels along the guide, the asymmetry), and the
# validation set decides whether 'mbnn' uses them; table1 (LuGre with drifted parameters: no effect of the
# position) keeps the paper's architecture
inputs_for_plant:
  realistic: [direction, ripple, position]
# the start conditions the 'mbnn_inputs' variant's start network is screened on besides start_region's own (a
# plant not named here: none), chosen on the validation set: on realistic, whose levels vary along the guide
# (60 mm) and drift with time, starts spread over 45 mm (about two magnet pitches), and those after a standstill
start_conditions_for_plant:
  realistic:
    - {start_positions: [0.0, 0.015, 0.03, 0.045], dwell_s: [0.0]}
    - {start_positions: [0.0, 0.015, 0.03, 0.045], dwell_s: [0.0, 0.5]}
