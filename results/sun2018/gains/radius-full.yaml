# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -4741.353889785305, kd_rad_s_per_m: -48.9882889382681}
  right: {kp_rad_per_m: 5658.296390688183, kd_rad_s_per_m: 53.28225386427145}
