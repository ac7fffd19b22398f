# The paper's rig: which single change lets a design survive the paper's 60 µm sensor offset?
# Each point changes one thing of problems/sun2018.yaml (one at a time, the rest as the file has it),
# tunes the decay design of the sampled loop (ζ ≥ 0.3, static sensitivity ≤ 50: the spec of
# problems/sun2018-decay.yaml, about a second a point; the shipped survive objective takes ~75 s a point)
# and measures its survival envelope in the nonlinear simulation.
name: paper-rig-60um
base: ../../../problems/sun2018.yaml
seed: 0
combine: one_at_a_time
sweep:
  - key: sensor.resolution_m            # base 2 µm
    values: [1.0e-6, 0.5e-6, 0.2e-6, 0.1e-6]
  - key: controller.derivative_filter_s # base 5 ms
    values: [1.0e-3, 2.0e-3, 3.0e-3, 8.0e-3]
  - key: controller.sample_time_s       # base 0.1 ms
    values: [5.0e-5, 2.0e-4, 5.0e-4]
  - key: servo.max_speed_rpm            # base 180 r/min
    values: [360, 720, 1800, 5000]
  - key: servo.derivative_on            # base: on the error
    values: [measurement]
  - key: magnet.theta0_deg              # base 40°
    values: [34, 37, 43, 46, 50]
  - key: balls[0].gap_compensation_m    # left ball, base 2.0 mm
    values: [1.6e-3, 1.8e-3, 2.2e-3, 2.4e-3]
  - key: balls[1].gap_compensation_m    # right ball, base 1.8 mm
    values: [1.4e-3, 1.6e-3, 2.0e-3, 2.2e-3]
tuning:
  objective: decay
  model: discrete
  min_damping: 0.3
  max_static_sensitivity: 50
  starts: 4
  simulate: false                       # the survival envelope is the nonlinear verdict
metrics: [decay, damping, static_sensitivity, survival]
survival: {kinds: [sensor, reference], tolerance: 0.05}
target: {column: survive_sensor_m, at_least: 60.0e-6}
