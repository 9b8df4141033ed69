# plant=realistic (PlantConfig.preset("realistic")): table1's nominal set, switch and sample time; the true
# stage is table1's drifted one plus what the learner's LuGre prior lacks (docs/design.md; the effects'
# model: lugre_torch.physics.params.Effects).
defaults:
  - table1
  - _self_
name: realistic
"true":
  friction:
    stribeck_exponent: 2.0        # Canudas de Wit et al. (1995), against the prior's 1
  effects:
    # the force ripple at the magnet pitch and its 2nd harmonic: ~2 % and 1 % of a 75 N rated force, the order
    # an ironcore motor's cogging and commutation ripple has
    ripple_amplitude: [1.5, 0.6]  # N
    ripple_phase: [0.0, 1.0]      # rad
    pitch: 0.024                  # m, the magnet pitch
    coulomb_variation: 0.08       # Coulomb and static levels +-8 % along the guide
    coulomb_wavelength: 0.06      # m, of that variation
    negative_coulomb: 0.88        # the negative direction 12 % lower in Coulomb friction
    negative_static: 0.94         # and 6 % lower in static friction
    drift_rate: -0.02             # 1/s, the levels falling 2 %/s (a run-long temperature drift, compressed)
