# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -3311.124773667374, kd_rad_s_per_m: -30.96826565459279}
  right: {kp_rad_per_m: 4091.71333148161, kd_rad_s_per_m: 34.377495650821395}
