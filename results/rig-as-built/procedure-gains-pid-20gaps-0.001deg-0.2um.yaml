# tuner design file (docs/gains-file.md); kp in rad/m, kd in rad*s/m, ki in rad/(m*s), derivative filter and reference prefilter time constants in s
format: tuner-gains/3
rig: sun2018
gains:
  left: {kp_rad_per_m: -2766.258569, kd_rad_s_per_m: -29.650439, ki_rad_per_m_s: -99.24351792}
  right: {kp_rad_per_m: 3493.344929, kd_rad_s_per_m: 32.90541071, ki_rad_per_m_s: -102.0984553}
derivative_filter_s: 0.004135363478
reference_filter_s: 0.02
