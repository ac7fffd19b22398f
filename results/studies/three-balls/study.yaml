# Three balls: for which gap spacings does a PD design exist that survives the file's quantisation?
# problems/three-balls.yaml, the large and the medium ball's force constants swept so that their effective
# gaps Δd + d at θ0 = 40° (the table's effective_gap columns; 3.0 and 6.0 mm in the file, the small ball
# stays at 4.25 mm) take 1.7, 2.2, 2.7, 3.2 mm and 5.0, 5.5, 6.0, 6.4 mm: k = m g (gap / sin θ0)², every
# air gap inside the sensor's 3.5 mm range. A point is feasible
# (status optimal) when the tuned design also passes tune's nonlinear check: rest under the 2 µm
# quantisation and a one-resolution reference step on each ball.
name: three-balls-spacing
base: ../../../problems/three-balls.yaml
seed: 0
sweep:
  - key: balls[1].force_constant_N_m2   # large ball, base 2.831e-5 (3.0 mm)
    values: [9.09e-6, 1.523e-5, 2.293e-5, 3.221e-5]
  - key: balls[2].force_constant_N_m2   # medium ball, base 8.12e-5 (6.0 mm)
    values: [5.638e-5, 6.823e-5, 8.12e-5, 9.238e-5]
tuning:
  objective: decay
  starts: 4
  time_limit_s: 60
  simulate: true
metrics: [decay, damping, static_sensitivity, survival]
survival: {kinds: [sensor], tolerance: 0.1}
