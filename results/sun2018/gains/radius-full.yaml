format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -4741.3539335948035, kd_rad_s_per_m: -48.98829730423707}
  right: {kp_rad_per_m: 5658.29644200272, kd_rad_s_per_m: 53.28226280871209}
