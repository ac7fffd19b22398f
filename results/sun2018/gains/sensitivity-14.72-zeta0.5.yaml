format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -14089.650520121755, kd_rad_s_per_m: -139.8899154953904}
  right: {kp_rad_per_m: 15644.113186254852, kd_rad_s_per_m: 146.43562261952798}
