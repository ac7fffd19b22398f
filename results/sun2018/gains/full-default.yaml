format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -3372.388985420491, kd_rad_s_per_m: -36.9984186417791}
  right: {kp_rad_per_m: 4125.439903298651, kd_rad_s_per_m: 40.190947575117335}
