format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -24859.655184405696, kd_rad_s_per_m: -345.95871513370946}
  right: {kp_rad_per_m: 27405.087719627376, kd_rad_s_per_m: 358.5547080331261}
