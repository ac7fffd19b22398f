# The gains printed in section 5.2 of the paper, read as SI (rad/m, rad·s/m).
format: tuner-gains/1
rig: sun2018
gains:
  left:  {kp_rad_per_m: -91745.97, kd_rad_s_per_m: -1326.62}
  right: {kp_rad_per_m: 117989.58, kd_rad_s_per_m: 1601.62}
