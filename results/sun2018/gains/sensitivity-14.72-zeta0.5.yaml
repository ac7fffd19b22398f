# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -14089.657972658044, kd_rad_s_per_m: -139.89006176080056}
  right: {kp_rad_per_m: 15644.121346939271, kd_rad_s_per_m: 146.43577268451196}
