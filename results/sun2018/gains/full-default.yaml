# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -3686.4952213501024, kd_rad_s_per_m: -36.34850150166179}
  right: {kp_rad_per_m: 4508.172972683449, kd_rad_s_per_m: 40.30008750238297}
