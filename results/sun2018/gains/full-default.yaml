# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -3594.083417907306, kd_rad_s_per_m: -35.984877231214476}
  right: {kp_rad_per_m: 4410.7014630620915, kd_rad_s_per_m: 39.85652853238322}
