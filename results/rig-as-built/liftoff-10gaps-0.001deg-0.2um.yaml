# Synthetic lift-off data (tuner-calibration/1) of the procedure 10gaps-0.001deg-0.2um: made by
# python scripts/procedure_results.py on the rig behind problems/sun2018-liftoff.yaml
# (sample_uncertainty(problems/sun2018.yaml, 1, seed=2026)), 10 stop gaps a ball from 1 mm to 3.5 mm,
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
  gap_m: 0.0012778438651930145
  angle_deg: 29.05497842945254
  source: lift-off
- ball: left
  gap_m: 0.0015557366267288904
  angle_deg: 31.854495022939737
  source: lift-off
- ball: left
  gap_m: 0.0018332259426862613
  angle_deg: 34.74121895041744
  source: lift-off
- ball: left
  gap_m: 0.0021111840255903487
  angle_deg: 37.73352961349472
  source: lift-off
- ball: left
  gap_m: 0.0023888945733371524
  angle_deg: 40.85424293417673
  source: lift-off
- ball: left
  gap_m: 0.002666519375849266
  angle_deg: 44.130501971709556
  source: lift-off
- ball: left
  gap_m: 0.002944348020581909
  angle_deg: 47.60369982364741
  source: lift-off
- ball: left
  gap_m: 0.0032222301666437188
  angle_deg: 51.326248024149194
  source: lift-off
- ball: left
  gap_m: 0.0034998436183075288
  angle_deg: 55.38499425102988
  source: lift-off
- ball: right
  gap_m: 0.0010000016284361036
  angle_deg: 30.63374694994663
  source: lift-off
- ball: right
  gap_m: 0.0012780365905406576
  angle_deg: 34.04508964009402
  source: lift-off
- ball: right
  gap_m: 0.0015550133230597626
  angle_deg: 37.597308632061605
  source: lift-off
- ball: right
  gap_m: 0.0018332983789149224
  angle_deg: 41.33504486884548
  source: lift-off
- ball: right
  gap_m: 0.002111153839710611
  angle_deg: 45.302976119440125
  source: lift-off
- ball: right
  gap_m: 0.0023893124566398993
  angle_deg: 49.57269556128265
  source: lift-off
- ball: right
  gap_m: 0.002666591145665241
  angle_deg: 54.264827247017955
  source: lift-off
- ball: right
  gap_m: 0.0029445737850436852
  angle_deg: 59.569828798319065
  source: lift-off
- ball: right
  gap_m: 0.003222119420947885
  angle_deg: 65.90694360714468
  source: lift-off
- ball: right
  gap_m: 0.0035000334929488446
  angle_deg: 74.53525400492245
  source: lift-off
