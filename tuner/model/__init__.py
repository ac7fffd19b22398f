"""Stage 1, the model: from a parameter file to the linear closed loop of every model.

``rig`` (the frozen, validated :class:`~tuner.model.rig.Rig`; ``load_rig``, ``rig_from_mapping``,
the bounded YAML reader), ``schema`` (the key table of the parameter file), ``magnetics`` (flux path,
lift law), ``plant`` (``operating_point``, ``linearise``, ``LinearModel``), ``closed_loop``
(``Gains``, ``closed_loop_basis``, ``closed_loop_matrix``, ``default_model``, ``gain_box``),
``design`` (``Design``: the gains with the derivative filter τ and the reference prefilter they were
made for) and ``gainsfile`` (``load_design``, ``dump_design``, ``load_gains``, ``dump_gains``). Imports
numpy, yaml, python-control (lazily) and the foundation modules only.
"""
