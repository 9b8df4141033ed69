# plant=table1 (PlantConfig.preset("table1")): the paper's Table 1 as identified (nominal) and the stage it
# drifted to (true), sampled at 2 kHz. The schema, with the types, the validation and what no plant file sets
# (plant.integrator, plant.divergence_factor, plant.max_memory_gb; every effect of true.effects neutral):
# lugre_torch.physics.loop.PlantConfig. A plant of your own is a copy of this file under another name (with
# that name below), or `defaults: [table1, _self_]` and what differs (as realistic.yaml), used as
# plant=<its name>; in a directory of your own: DIR/plant/<name>.yaml with hydra.searchpath=[file://DIR].
name: table1          # recorded in results.json / summary.json
simulated: "true"     # the set the real plant runs: "true" or "nominal"
dt: 5.0e-4            # s, the servo sample time T
nominal:              # Table 1: what the designer identified (controller design, feedforward, the learner's nominal plant)
  J: 5.37             # kg, moving mass
  B: 111.65           # kg/s, viscous damping of the plant
  friction:           # LuGre, eqs 2-6
    Fs: 21.49         # N, stick (break-away) force
    Fc: 13.02         # N, Coulomb force
    vs: 5.01e-3       # m/s, Stribeck velocity
    sigma0: 2.61e6    # N/m, bristle stiffness
    sigma1: 1.28e4    # N s/m, bristle damping
    sigma2: 0.0       # N s/m, viscous term inside F (the stage's B is separate)
    stribeck_exponent: 1.0  # delta in g(v) (the paper's eq 6)
# true: Table 1 after a drift (section 3.3: friction changes with humidity and temperature): J +1 %, B +3 %,
# Fs +30 %, Fc +25 %, vs -20 %, sigma0 -40 %, sigma1 +30 % (params.DRIFT), written out as decimals
"true":               # (quoted: a bare true is YAML's boolean)
  J: 5.4237           # kg
  B: 114.9995         # kg/s
  friction:
    Fs: 27.937        # N
    Fc: 16.275        # N
    vs: 0.004008      # m/s
    sigma0: 1.566e6   # N/m
    sigma1: 1.664e4   # N s/m
    sigma2: 0.0       # N s/m
    stribeck_exponent: 1.0
stribeck:             # the paper's switch of g(v)'s Stribeck term (section 2.3, params.StribeckSwitch)
  mode: paper         # paper: off once |v| left the Stribeck region, re-armed at standstill; always: plain LuGre
  exit_fraction: 0.01 # the Stribeck term's decay (of Fs - Fc) at the exit velocity
  standstill_velocity: 1.0e-4  # m/s
  rearm_time: 0.5     # s standing still before the term is re-armed
