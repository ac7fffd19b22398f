format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -14045.654466503482, kd_rad_s_per_m: -139.5475646355621}
  right: {kp_rad_per_m: 15598.337584007963, kd_rad_s_per_m: 146.08999065696972}
