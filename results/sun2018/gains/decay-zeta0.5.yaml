format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -14039.084885505694, kd_rad_s_per_m: -139.16254061788152}
  right: {kp_rad_per_m: 15589.910946875118, kd_rad_s_per_m: 145.69196917189447}
