format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -3273.792464571606, kd_rad_s_per_m: -33.653579815222045}
  right: {kp_rad_per_m: 4011.4979269701757, kd_rad_s_per_m: 36.82424917227885}
