# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -3323.936858543346, kd_rad_s_per_m: -32.36438506235068}
  right: {kp_rad_per_m: 4096.409748453186, kd_rad_s_per_m: 35.945041371114634}
