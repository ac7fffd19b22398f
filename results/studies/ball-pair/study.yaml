# The ball pair: survivable offset and static sensitivity against the ratio of the balls' equilibrium
# gaps. At equilibrium Δd_j + d_j = sin θ0 · sqrt(k_j/(m_j g)), so the right ball's force constant k2
# sets the ratio (Δd2 + d2)/(Δd1 + d1) = sqrt(k2 m1/(k1 m2)) (the table's effective_gap columns);
# at k2 = k1 m2/m1 = 5.68e-5 N·m² the ratio is 1 and no gains can tell the balls apart.
name: ball-pair-gap-ratio
base: ../../../problems/sun2018.yaml
seed: 0
sweep:
  - key: balls[1].force_constant_N_m2   # base 4.06e-5 (ratio 0.845)
    values: [1.6e-5, 2.0e-5, 2.5e-5, 3.0e-5, 3.5e-5, 4.06e-5, 4.6e-5, 5.2e-5, 5.68e-5, 6.2e-5, 7.0e-5, 8.0e-5, 9.0e-5]
tuning:
  objective: decay
  model: discrete
  min_damping: 0.3
  max_static_sensitivity: 50
  starts: 4
  time_limit_s: 60
  simulate: false
metrics: [decay, damping, static_sensitivity, survival]
survival: {kinds: [sensor, reference], tolerance: 0.05}
