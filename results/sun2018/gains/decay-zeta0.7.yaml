format: tuner-gains/1
rig: sun2018
gains:  # kp in rad/m, kd in rad*s/m
  left: {kp_rad_per_m: -2183.4107385454854, kd_rad_s_per_m: -27.560046652694567}
  right: {kp_rad_per_m: 2800.9886458813526, kd_rad_s_per_m: 31.450876431640367}
