# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -2183.4245341004116, kd_rad_s_per_m: -27.56018397063168}
  right: {kp_rad_per_m: 2801.004423569035, kd_rad_s_per_m: 31.451017464894072}
