"""The report layer: the content of each command's report and the figures.

``commands`` (``model_report``, ``check_report``, ``tune_report``, ``simulate_report``, …: the dicts
``tuner COMMAND --json`` prints, shared by the CLI and ``scripts/make_results.py``), ``region``
(``region_report``, ``polyhedron_report``) and ``plots`` (the only module that imports matplotlib).
"""
