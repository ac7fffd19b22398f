# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -1626.407191770122, kd_rad_s_per_m: -18.96537387153522}
  right: {kp_rad_per_m: 2153.5605324321427, kd_rad_s_per_m: 21.98518810791598}
derivative_filter_s: 0.005
reference_filter_s: 0.02
