# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -138173.66776125183, kd_rad_s_per_m: -1806.9948597163843}
  right: {kp_rad_per_m: 148868.76503513433, kd_rad_s_per_m: 1841.208620399784}
