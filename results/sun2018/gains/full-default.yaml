# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -3432.922387529574, kd_rad_s_per_m: -33.40926258809005}
  right: {kp_rad_per_m: 4226.062675782211, kd_rad_s_per_m: 37.00454556515996}
