# Synthetic lift-off data (tuner-calibration/1) of the procedure 20gaps-0.0005deg-0.1um: made by
# python scripts/procedure_results.py on the rig behind problems/sun2018-liftoff.yaml
# (sample_uncertainty(problems/sun2018.yaml, 1, seed=2026)), 20 stop gaps a ball from 1 mm to 3.5 mm,
# angles to 0.0005 deg and gaps to 1e-07 m (1 sigma), noise seed 1. NOT measured.
format: tuner-calibration/1
angle_sd_deg: 0.0005
gap_sd_m: 1.0e-07
mass_rel: 0.001
points:
- ball: left
  gap_m: 0.0010000345584192064
  angle_deg: 26.333882070367057
  source: lift-off
- ball: left
  gap_m: 0.0011316119910760392
  angle_deg: 27.61400210883907
  source: lift-off
- ball: left
  gap_m: 0.0012632484303235095
  angle_deg: 28.911439366044664
  source: lift-off
- ball: left
  gap_m: 0.0013946831467817273
  angle_deg: 30.22470637352465
  source: lift-off
- ball: left
  gap_m: 0.001526352246713303
  angle_deg: 31.555775325282845
  source: lift-off
- ball: left
  gap_m: 0.0016578975790662368
  angle_deg: 32.90663945239201
  source: lift-off
- ball: left
  gap_m: 0.0017894000388018261
  angle_deg: 34.27821935841574
  source: lift-off
- ball: left
  gap_m: 0.0019210044196476795
  angle_deg: 35.67358880617672
  source: lift-off
- ball: left
  gap_m: 0.0020526355511581167
  angle_deg: 37.09326044188941
  source: lift-off
- ball: left
  gap_m: 0.0021841323354695537
  angle_deg: 38.54085673490342
  source: lift-off
- ball: left
  gap_m: 0.0023157902879022622
  angle_deg: 40.01852763180007
  source: lift-off
- ball: left
  gap_m: 0.0024474978274340716
  angle_deg: 41.52996023645145
  source: lift-off
- ball: left
  gap_m: 0.002578676252173156
  angle_deg: 43.0758743762807
  source: lift-off
- ball: left
  gap_m: 0.0027105088385802685
  angle_deg: 44.664551605164945
  source: lift-off
- ball: left
  gap_m: 0.002842126627457645
  angle_deg: 46.29809494284388
  source: lift-off
- ball: left
  gap_m: 0.002973895994401821
  angle_deg: 47.981498130000105
  source: lift-off
- ball: left
  gap_m: 0.003105225397394024
  angle_deg: 49.724663707832484
  source: lift-off
- ball: left
  gap_m: 0.0032369067755627784
  angle_deg: 51.53121141224197
  source: lift-off
- ball: left
  gap_m: 0.00336836965199441
  angle_deg: 53.41301375557649
  source: lift-off
- ball: left
  gap_m: 0.0035000167464744225
  angle_deg: 55.38530595031441
  source: lift-off
- ball: right
  gap_m: 0.0009998772647945755
  angle_deg: 30.633680939521042
  source: lift-off
- ball: right
  gap_m: 0.0011315717430004483
  angle_deg: 32.23265518882869
  source: lift-off
- ball: right
  gap_m: 0.0012631480677400568
  angle_deg: 33.8613073181812
  source: lift-off
- ball: right
  gap_m: 0.0013947404007289689
  angle_deg: 35.521199031070864
  source: lift-off
- ball: right
  gap_m: 0.0015263751642808627
  angle_deg: 37.21760742564777
  source: lift-off
- ball: right
  gap_m: 0.001657926821672562
  angle_deg: 38.951952080964936
  source: lift-off
- ball: right
  gap_m: 0.0017895468494389048
  angle_deg: 40.731409204648756
  source: lift-off
- ball: right
  gap_m: 0.0019211405476407763
  angle_deg: 42.55992822635052
  source: lift-off
- ball: right
  gap_m: 0.0020527230256676813
  angle_deg: 44.445180119850505
  source: lift-off
- ball: right
  gap_m: 0.002184085651426756
  angle_deg: 46.39340083755891
  source: lift-off
- ball: right
  gap_m: 0.0023157948839120875
  angle_deg: 48.415138121679085
  source: lift-off
- ball: right
  gap_m: 0.0024472702022401375
  angle_deg: 50.520712143967074
  source: lift-off
- ball: right
  gap_m: 0.002578967326874337
  angle_deg: 52.727056779269645
  source: lift-off
- ball: right
  gap_m: 0.002710549866350647
  angle_deg: 55.05296875558703
  source: lift-off
- ball: right
  gap_m: 0.00284194038442126
  angle_deg: 57.52362660397605
  source: lift-off
- ball: right
  gap_m: 0.0029738066752230696
  angle_deg: 60.17693500150996
  source: lift-off
- ball: right
  gap_m: 0.003105182076436413
  angle_deg: 63.06884684709353
  source: lift-off
- ball: right
  gap_m: 0.003236867449914779
  angle_deg: 66.28671540969992
  source: lift-off
- ball: right
  gap_m: 0.0033683865310605737
  angle_deg: 69.9898213508663
  source: lift-off
- ball: right
  gap_m: 0.003499988998923529
  angle_deg: 74.53492207675812
  source: lift-off
