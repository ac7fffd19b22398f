# Three balls: for which gap spacings does a PD design exist that survives the file's quantisation?
# problems/three-balls.yaml, the large and the medium ball's force constants swept (their effective
# gaps at θ0 = 40°: 3.0 and 6.0 mm in the file; the small ball stays at 4.25 mm). A point is feasible
# (status optimal) when the tuned design also passes tune's nonlinear check: rest under the 2 µm
# quantisation and a one-resolution reference step on each ball.
name: three-balls-spacing
base: ../../../problems/three-balls.yaml
seed: 0
sweep:
  - key: balls[1].force_constant_N_m2   # large ball, base 2.831e-5 (3.0 mm)
    values: [1.3e-5, 2.0e-5, 2.831e-5, 3.8e-5]
  - key: balls[2].force_constant_N_m2   # medium ball, base 8.12e-5 (6.0 mm)
    values: [5.0e-5, 8.12e-5, 1.2e-4, 1.6e-4]
tuning:
  objective: decay
  starts: 4
  time_limit_s: 60
  simulate: true
metrics: [decay, damping, static_sensitivity, survival]
survival: {kinds: [sensor], tolerance: 0.1}
