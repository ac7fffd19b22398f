# The paper's rig with the shipped tuning: every point tuned by tune --objective survive (gains and
# derivative filter τ, ζ ≥ 0.2 on the sampled loop: problems/sun2018.yaml's own tuning section), the
# search cut at 60 s a point, then its survival envelope. One at a time around the file, the changes
# the decay-design study (../paper-rig) ranked highest: does the best design of each changed rig
# survive the paper's 60 µm sensor offset?
name: paper-rig-60um-survive
base: ../../../problems/sun2018.yaml
seed: 0
combine: one_at_a_time
sweep:
  - key: servo.max_speed_rpm            # base 180 r/min
    values: [360, 1800]
  - key: sensor.resolution_m            # base 2 µm
    values: [0.5e-6]
  - key: magnet.theta0_deg              # base 40°
    values: [37, 43]
  - key: balls[1].gap_compensation_m    # right ball, base 1.8 mm
    values: [1.6e-3, 2.2e-3]
tuning:
  time_limit_s: 60
  simulate: false                       # the survival envelope below is the nonlinear verdict
metrics: [decay, damping, static_sensitivity, survival]
survival: {kinds: [sensor, reference], tolerance: 0.05}
target: {column: survive_sensor_m, at_least: 60.0e-6}
