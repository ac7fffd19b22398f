# Synthetic lift-off data (tuner-calibration/1) of the procedure 20gaps-0.001deg-0.2um: made by
# python scripts/procedure_results.py on the rig behind problems/sun2018-liftoff.yaml
# (sample_uncertainty(problems/sun2018.yaml, 1, seed=2026)), 20 stop gaps a ball from 1 mm to 3.5 mm,
# angles to 0.001 deg and gaps to 2e-07 m (1 sigma), noise seed 1. NOT measured.
format: tuner-calibration/1
angle_sd_deg: 0.001
gap_sd_m: 2.0e-07
mass_rel: 0.001
points:
- ball: left
  gap_m: 0.001000069116838413
  angle_deg: 26.334292879438806
  source: lift-off
- ball: left
  gap_m: 0.0011316450347836576
  angle_deg: 27.61335053022327
  source: lift-off
- ball: left
  gap_m: 0.0012633389659101768
  angle_deg: 28.911662553330846
  source: lift-off
- ball: left
  gap_m: 0.0013946294514581912
  angle_deg: 30.22499693257675
  source: lift-off
- ball: left
  gap_m: 0.0015263887039529214
  angle_deg: 31.555922391531173
  source: lift-off
- ball: left
  gap_m: 0.0016579004212903684
  angle_deg: 32.90691280888531
  source: lift-off
- ball: left
  gap_m: 0.001789326393393126
  angle_deg: 34.27813790344174
  source: lift-off
- ball: left
  gap_m: 0.0019209562077164115
  angle_deg: 35.67388822928303
  source: lift-off
- ball: left
  gap_m: 0.002052639523368865
  angle_deg: 37.093114213513935
  source: lift-off
- ball: left
  gap_m: 0.002184054144623318
  angle_deg: 38.540728138783116
  source: lift-off
- ball: left
  gap_m: 0.002315791102120314
  angle_deg: 40.018389830347424
  source: lift-off
- ball: left
  gap_m: 0.002447627233815511
  angle_deg: 41.5304635986091
  source: lift-off
- ball: left
  gap_m: 0.0025784051359252595
  angle_deg: 43.07492986965772
  source: lift-off
- ball: left
  gap_m: 0.002710491361371063
  angle_deg: 44.66434050995915
  source: lift-off
- ball: left
  gap_m: 0.0028421479917573947
  angle_deg: 46.2982036038094
  source: lift-off
- ball: left
  gap_m: 0.002974107778277326
  angle_deg: 47.98094211961876
  source: lift-off
- ball: left
  gap_m: 0.0031051876368933112
  angle_deg: 49.72568509363623
  source: lift-off
- ball: left
  gap_m: 0.0032369714458623986
  angle_deg: 51.531542943928166
  source: lift-off
- ball: left
  gap_m: 0.0033683182513572414
  angle_deg: 53.41218971799107
  source: lift-off
- ball: left
  gap_m: 0.0035000334929488446
  angle_deg: 55.38536045735832
  source: lift-off
- ball: right
  gap_m: 0.000999754529589151
  angle_deg: 30.63333932619015
  source: lift-off
- ball: right
  gap_m: 0.0011315645386324755
  angle_deg: 32.23218281301716
  source: lift-off
- ball: right
  gap_m: 0.0012631382407432717
  angle_deg: 33.86135505969494
  source: lift-off
- ball: right
  gap_m: 0.0013947439593526743
  angle_deg: 35.52094588524171
  source: lift-off
- ball: right
  gap_m: 0.0015264345390880415
  angle_deg: 37.218053009124915
  source: lift-off
- ball: right
  gap_m: 0.0016579589065030184
  angle_deg: 38.951542965851246
  source: lift-off
- ball: right
  gap_m: 0.0017896200146672835
  angle_deg: 40.73115848463952
  source: lift-off
- ball: right
  gap_m: 0.001921228463702605
  angle_deg: 42.55939233264208
  source: lift-off
- ball: right
  gap_m: 0.002052814472387994
  angle_deg: 44.4451700881232
  source: lift-off
- ball: right
  gap_m: 0.0021839607765377226
  angle_deg: 46.39324388782292
  source: lift-off
- ball: right
  gap_m: 0.002315800294139965
  angle_deg: 48.415274517348664
  source: lift-off
- ball: right
  gap_m: 0.0024471719834276433
  angle_deg: 50.52015845744349
  source: lift-off
- ball: right
  gap_m: 0.0025789872853276222
  angle_deg: 52.72682340446121
  source: lift-off
- ball: right
  gap_m: 0.00271057341691182
  angle_deg: 55.05334851534827
  source: lift-off
- ball: right
  gap_m: 0.0028417755056846248
  angle_deg: 57.523753798034306
  source: lift-off
- ball: right
  gap_m: 0.002973929139919823
  angle_deg: 60.17678623808777
  source: lift-off
- ball: right
  gap_m: 0.0031051009949780895
  angle_deg: 63.06922296900712
  source: lift-off
- ball: right
  gap_m: 0.0032368927945664
  angle_deg: 66.28716335123532
  source: lift-off
- ball: right
  gap_m: 0.0033683520094895687
  angle_deg: 69.98908044172944
  source: lift-off
- ball: right
  gap_m: 0.0034999779978470576
  angle_deg: 74.53469916268162
  source: lift-off
