format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -25248.324318594925, kd_rad_s_per_m: -351.72607293825985}
  right: {kp_rad_per_m: 27842.656723295957, kd_rad_s_per_m: 364.8437863450985}
