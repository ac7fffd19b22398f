# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -3273.792418552692, kd_rad_s_per_m: -33.6535784770302}
  right: {kp_rad_per_m: 4011.4978749576626, kd_rad_s_per_m: 36.82424782961751}
