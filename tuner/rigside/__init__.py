"""Stage 3, the rig side: the discrete PD law exactly as the rig's real-time controller runs it.

``controller`` (``RigController``, ``ControllerConfig``, the trip rule). numpy only, so the hardware
side can vendor it; the simulation runs this same implementation.
"""
