"""Stage 3, the rig side: the discrete PD law exactly as the rig's real-time controller runs it.

``controller`` (``RigController``, ``ControllerConfig``, the trip rule), ``controllaw`` (the law itself) and
``codegen`` (that law as C99 for the rig's real-time task). numpy only, so the hardware side can vendor it; the
simulation runs this same implementation.
"""
