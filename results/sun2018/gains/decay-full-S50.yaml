# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -3372.3914980600393, kd_rad_s_per_m: -36.998505913171236}
  right: {kp_rad_per_m: 4125.442808245, kd_rad_s_per_m: 40.19103897943412}
