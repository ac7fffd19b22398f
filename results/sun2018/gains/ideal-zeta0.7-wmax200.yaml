format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -137739.81266327814, kd_rad_s_per_m: -1801.9784400723238}
  right: {kp_rad_per_m: 148414.53040323054, kd_rad_s_per_m: 1836.1582782596481}
