# The paper's rig with the shipped tuning: every point tuned by tune --objective survive (gains and
# derivative filter τ, ζ ≥ 0.2 on the sampled loop: problems/sun2018.yaml's own tuning section), the
# CMA-ES search ended by a budget of 120 generations of 12 candidates (40 from each of its three best
# start designs: the shipped search, ended by its count rather than the clock, so that the table is the
# same on every machine, serially and on Dask), then its survival envelope. One at a time around the
# file, the changes the decay-design study (../paper-rig) ranked highest: does the best design of each
# changed rig survive the paper's 60 µm sensor offset?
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
  survive_generations: 120              # the budget that ends every point's search (about 50 s idle)
  survive_popsize: 12
  time_limit_s: 900                     # a safety cap, not reached (it would cut the search by the clock)
  simulate: false                       # the survival envelope below is the nonlinear verdict
metrics: [decay, damping, static_sensitivity, survival]
survival: {kinds: [sensor, reference], tolerance: 0.05}
target: {column: survive_sensor_m, at_least: 60.0e-6}
