# The magnetic circuit: the yoke geometry that gives the best rig under the paper-rig study's spec.
# base.yaml is problems/sun2018.yaml with the force constants and gap compensations derived from a
# flux-path geometry (paper eqs. 1–12; the same k and Δd for both balls, so the balls differ by mass).
name: magnetic-circuit-yoke
base: base.yaml
seed: 0
sweep:
  - key: magnetic_circuit.yoke_gap_m
    values: [0.3e-3, 0.5e-3, 0.8e-3, 1.2e-3]
  - key: magnetic_circuit.leg_width_m
    values: [3.0e-3, 4.0e-3, 5.0e-3, 6.0e-3, 7.0e-3]
tuning:
  objective: decay
  model: discrete
  min_damping: 0.3
  max_static_sensitivity: 50
  starts: 4
  simulate: false
metrics: [decay, damping, static_sensitivity, survival]
survival: {kinds: [sensor, reference], tolerance: 0.05}
