"""The tuning backends: one module per formulation, the only place CasADi and CVXPY are imported.

``casadi_backend`` (``solve_casadi``: barrier continuation on the Routh entries), ``factor_backend``
(``solve_factor``: the real factors of the closed-loop polynomial), ``cvxpy_backend`` (``solve_lmi``,
``chebyshev_centre``) and ``casadi_common`` (what the CasADi formulations share: IPOPT statuses and
deadline, scaling, the one multi-start driver ``multistart``, ``best_of``). No backend imports another.
"""
