"""Ajna (thesis ch. 2): dense optical flow and its heteroscedastic aleatoric uncertainty from two RGB frames.

Reads WorldGen shards only through :mod:`worldgen.data`; the ``ajna`` command trains, evaluates,
predicts and scores the uncertainty-driven applications (dodging, navigation, gap, pile).
"""
