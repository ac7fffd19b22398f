# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -14039.084885505688, kd_rad_s_per_m: -139.16254061788146}
  right: {kp_rad_per_m: 15589.910946875116, kd_rad_s_per_m: 145.69196917189444}
derivative_filter_s: 0.005
reference_filter_s: 0.02
