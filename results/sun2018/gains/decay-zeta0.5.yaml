# tuner gains file (docs/gains-file.md); kp in rad/m, kd in rad*s/m
format: tuner-gains/1
rig: sun2018
gains:
  left: {kp_rad_per_m: -14039.084885505737, kd_rad_s_per_m: -139.162540617885}
  right: {kp_rad_per_m: 15589.910946875183, kd_rad_s_per_m: 145.6919691718981}
