format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -4741.353933532928, kd_rad_s_per_m: -48.98829729699438}
  right: {kp_rad_per_m: 5658.296441932993, kd_rad_s_per_m: 53.28226280097772}
