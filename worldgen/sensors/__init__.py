"""Sensor models applied to rendered arrays: rigs and stereo, the 8x8 ToF "L5", the event camera, lens effects.

Modules (each one thing, importable alone; this package imports none of them eagerly):

- :mod:`.rig` the scene's cameras from the rig (extrinsics, stereo pairs, dataset.json camera table),
- :mod:`.tof` the VL53L5CX-like multizone ToF,
- :mod:`.stereo` disparity ground truth,
- :mod:`.timing` temporal upsampling (sub-frame scenes for the event camera),
- :mod:`.events` the DVS event model, event frames and voxel grids,
- :mod:`.lens` Brown-Conrady distortion, chromatic aberration, vignetting (remaps ground truth too),
- :mod:`.noise` bloom, exposure, shot/read noise, gamma,
- :mod:`.pipeline` what the shard writer calls: render one camera and apply its sensors.

The ``[[sensors]]`` tables they read are schema, in :mod:`worldgen.spec.sensors`.
Sensors read rendered arrays and the scene model; they never write files (the writer does).
"""
