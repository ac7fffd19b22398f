# The rig of Sun, Wei, Jin, Jin & Oka, "Parallel permanent magnetic suspension system with flux
# path control", Chinese Journal of Scientific Instrument (tables 1 and 2). Left ball = small ball.
# Units are in every key name; angles in degrees, everything else SI.
name: sun2018
gravity_m_s2: 9.81
balls:
  - name: left                  # the small ball (paper: ball 1, PD1)
    mass_kg: 0.0597
    force_constant_N_m2: 2.56e-5
    gap_compensation_m: 2.0e-3
    gap_m: 2.2e-3               # stated gap d1 (table 2)
    damping_N_s_per_m: 0.0      # the paper sets c1 = c2 = 0
  - name: right                 # the large ball (paper: ball 2, PD2)
    mass_kg: 0.1325
    force_constant_N_m2: 4.06e-5
    gap_compensation_m: 1.8e-3
    gap_m: 1.8e-3
    damping_N_s_per_m: 0.0
magnet:
  theta0_deg: 40
  angle_range_deg: [0, 90]      # 0° sends no flux through the balls; 90° is the maximum of sin²θ
servo:                          # Harmonic Drive RH-5A-8802, table 1; PD3 gains of section 5.2
  inertia_kg_m2: 6.3e-4
  kp3_N_m_per_rad: 47.56
  kd3_N_m_s_per_rad: 0.29
  derivative_on: error          # J θ̈ = kp3 e + kd3 ė, e = θ_ref − θ
  max_speed_rpm: 180            # maximum speed (rated: 88 r/min)
  angle_limits_deg: [0, 90]
sensor:                         # eddy-current displacement sensor, table 1
  range_m: [0.0, 3.5e-3]
  resolution_m: 2.0e-6
controller:
  # The paper gives no sample time. A dSPACE board runs a loop like this at 10 kHz without
  # effort, and 0.1 ms is 1/50 of the fastest open-loop time constant (1/sqrt(a) ≈ 14 ms)
  # and far below the servo loop's time constant (J/kd3 ≈ 2.2 ms).
  sample_time_s: 1.0e-4
  # Derivative from a filtered difference s/(τs + 1). The nonlinear simulation decides τ: the
  # 2 µm quantisation steps become kd·2 µm/(τ + T) angle spikes, which the servo's derivative on
  # the error turns into speed-limit saturation. With τ ≤ 2 ms every design tuned here loses a
  # ball at rest (results/sun2018/simulation.md); τ = 5 ms holds them, at the price of phase lag
  # that the `full` model accounts for (tuning.model below).
  derivative_filter_s: 5.0e-3
  computation_delay_samples: 1  # output written one sample after the reading, as on dSPACE
  # Reference prefilter 1/(τ_r s + 1), outside the loop. Without it a reference step Δr on ball j
  # jumps the command by kp_j·Δr, and the servo's derivative on the error turns that into the speed
  # kick (kd3/J)·kp_j·Δr: at kp ≈ 4000 rad/m it reaches the 180 r/min limit at Δr ≈ 10 µm
  # (results/sun2018/survival.md). 20 ms spreads the step below a third of the loop's own slowest
  # time constant (1/decay ≈ 60 ms), so tracking barely slows and the kick is T/(τ_r + T) ≈ 0.5 % of it.
  reference_filter_s: 2.0e-2
uncertainty:                    # plausible tolerances, not from the paper
  mass_rel: 0.01                # balls weighed to ±1 %
  force_constant_rel: 0.05      # k_j fitted from force measurements: ±5 %
  gap_compensation_rel: 0.05
  theta0_rel: 0.01
tuning:
  # The main job: the design that survives the disturbances below on the rig that runs (the sampled
  # loop, docs/discrete.md), with gains and the derivative filter τ tuned together (docs/survival.md).
  model: discrete
  objective: survive
  # ζ ≥ 0.3 starves the survival search (few candidates pass) and S ≤ 50, the old bound of the decay
  # design, excludes every design found that survives 9 µm or more (results/sun2018/survival.md).
  min_damping: 0.2
  kp_bound_rad_per_m: 2.0e5     # the box the region maps and the tuner search; it contains
  kd_bound_rad_s_per_m: 4.0e3   # the published gains (|kp| ≤ 1.2e5, |kd| ≤ 1.6e3)
  time_limit_s: 900
  # What the shipped design must survive, each ball, both signs, at every quantisation phase
  # (docs/survival.md): ±10 µm of sensor offset and of reference step.
  disturbances:
    - {kind: sensor, ball: each, magnitude_m: 1.0e-5}
    - {kind: reference, ball: each, magnitude_m: 1.0e-5}
  max_rest_jitter_m: 1.5e-4
rig_units:                      # the dSPACE I/O: sensor amplifier and servo-drive command (assumed)
  sensor_V_per_m: 2857.0        # 10 V over the 3.5 mm range
  angle_command: deg
