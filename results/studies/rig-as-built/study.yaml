# The rig as built: which tolerance does each controller structure hold, on the paper's rig and with a
# faster servo (the strongest lever of ../paper-rig-survive)? Every point is problems/sun2018.yaml with
# the controller structure (the paper's pd, or pid: pd plus one integrator, docs/structures.md), the
# servo's speed limit and its uncertainty box scaled by uncertainty.scale (a factor on every tolerance:
# 1 is the file's box, k ±5 %, m ±1 %, Δd ±5 %, θ0 ±1 %). The design of each structure and speed is the
# shipped survive search on the nominal rig (gains, τ and, for pid, the integral gains), ended by a budget of
# 24 CMA-ES generations of 12 candidates (one round of the robust mode; the main job runs up to 120) so that
# the table is the same on every machine; the points of one design share it (docs/studies.md). Each point
# then runs the file's acceptance check — the ±10 µm sensor offsets and reference steps of
# tuning.disturbances, each ball, both signs, 4 quantisation phases, and rest — on 60 fresh rigs of its own
# box (the same 60 draws, scaled, at every scale). 60 of 60 passing bounds P(fail) ≤ 4.9 % at 95 %; the
# 299-rig certificate of the robust designs is results/rig-as-built/robust.md.
name: rig-as-built
base: ../../../problems/sun2018.yaml
seed: 0
combine: product
sweep:
  - key: controller.structure           # base: pd
    values: [pd, pid]
  - key: servo.max_speed_rpm            # base 180 r/min
    values: [180, 360, 1800, 5000]
  - key: uncertainty.scale              # base 1: the file's box
    logspace: [0.0005, 0.2, 25]
tuning:
  survive_generations: 24               # the budget that ends every design's search
  survive_popsize: 12
  time_limit_s: 3600                    # a safety cap, not reached (it would cut the search by the clock)
  simulate: false                       # the certificate below is the nonlinear verdict
metrics: [decay, damping, static_sensitivity, certificate]
certificate: {rigs: 60, phases: 4}
