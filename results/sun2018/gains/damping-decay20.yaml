format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -1626.4010606698405, kd_rad_s_per_m: -18.96533251479669}
  right: {kp_rad_per_m: 2153.553434896991, kd_rad_s_per_m: 21.985147748669128}
