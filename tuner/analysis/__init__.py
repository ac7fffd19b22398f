"""Stage 2, analysis: what a design does on the linear model.

``routh`` (the one Routh core, numeric and symbolic), ``stability`` (``analyse``, ``classify``,
``hurwitz_conditions``), ``robustness`` (``margins``, ``noise_angle_rms``, ``robustness_radius``) and
``region`` (``slice_grid``, ``kp_polyhedron``, ``volume_fraction``). Imports the model; never a solver,
the plots or the CLI.
"""
