# Synthetic lift-off data (tuner calibrate, format tuner-calibration/1): each point is the servo angle at which
# a ball lifts off a stop at a known gap. NOT measured: made for one rig drawn from problems/sun2018.yaml's
# uncertainty box (tuner.model.plants.sample_uncertainty(rig, 1, seed=2026)) with Gaussian errors of the
# stated standard uncertainties, by
#   tuner.model.calibration.liftoff_points(rig, plant, [3.0e-3, 2.0e-3, 1.2e-3], 0.01, 2e-6, seed=1, mass_rel=0.001)
# (tests/test_calibration.py rebuilds this file from that call). The rig behind it, for comparison:
#   left: mass 0.0593166 kg, force constant 2.55162e-05 N m2, gap compensation 1.97098 mm
#   right: mass 0.132871 kg, force constant 4.00742e-05 N m2, gap compensation 1.85229 mm
#   magnet angle offset 0.3241 deg
format: tuner-calibration/1
angle_sd_deg: 0.01
gap_sd_m: 2.0e-06
mass_rel: 0.001
points:
- ball: left
  gap_m: 0.0030006911683841298
  angle_deg: 48.33374970019644
  source: lift-off
- ball: left
  gap_m: 0.002000660874152367
  angle_deg: 36.50916974782417
  source: lift-off
- ball: left
  gap_m: 0.001201810711733346
  angle_deg: 28.29133359176426
  source: lift-off
- ball: right
  gap_m: 0.0029989260935292797
  angle_deg: 60.739936408066434
  source: lift-off
- ball: right
  gap_m: 0.0020007291447923722
  angle_deg: 43.687069695561
  source: lift-off
- ball: right
  gap_m: 0.0012000568444826315
  angle_deg: 33.081417913833555
  source: lift-off
