format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -3273.792418552693, kd_rad_s_per_m: -33.653578477030244}
  right: {kp_rad_per_m: 4011.497874957663, kd_rad_s_per_m: 36.82424782961755}
