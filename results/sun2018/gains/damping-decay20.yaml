# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -1626.4071917701222, kd_rad_s_per_m: -18.965373871535263}
  right: {kp_rad_per_m: 2153.560532432143, kd_rad_s_per_m: 21.985188107916024}
