"""NudgeSeg (thesis ch. 3): segmenting unknown objects in a pile by moving the camera, then nudging.

Runs in :class:`worldgen.interactive.PileEnv`. Modules: ``flow`` (flow sources: ground truth with the
thesis's injected noise, or Ajna when installed), ``cluster`` (DBSCAN with eqs. 3.2-3.4),
``policy`` (the first nudge, eq. 3.1; the kappa policy, eq. 3.5), ``refine`` (mask propagation and
Algorithm 1), ``episode`` (the whole loop with verification and termination), ``baselines``,
``metrics`` (eqs. 3.8-3.9), ``evaluate`` and ``record`` (episodes as dataset shards, contact sheets).
"""

__version__ = "0.1.0"
