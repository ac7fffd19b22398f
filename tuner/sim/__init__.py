"""Stage 4, simulation: the nonlinear closed loop with the rig-side controller.

``simulate`` (``simulate``, ``monte_carlo``, ``controller_config``, ``Step``), ``survival``
(``survival_envelope``: it runs simulations, so it sits here rather than in analysis) and
``validation`` (``validate_design``, the check tune and export run). Imports the model, the analysis
and the rig side; never a solver, the plots or the CLI.
"""
