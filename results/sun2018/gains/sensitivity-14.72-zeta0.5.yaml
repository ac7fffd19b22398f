# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, derivative filter and reference prefilter time constants in s
format: tuner-gains/2
rig: sun2018
gains:
  left: {kp_rad_per_m: -14089.657972658044, kd_rad_s_per_m: -139.89006176080056}
  right: {kp_rad_per_m: 15644.121346939271, kd_rad_s_per_m: 146.43577268451196}
derivative_filter_s: 0.005
reference_filter_s: 0.02
