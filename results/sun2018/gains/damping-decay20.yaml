format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -1626.40116375363, kd_rad_s_per_m: -18.96533321696388}
  right: {kp_rad_per_m: 2153.5535542375337, kd_rad_s_per_m: 21.985148435527165}
