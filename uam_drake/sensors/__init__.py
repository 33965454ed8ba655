"""Simulated sensors: the on-arm VTK camera, the station's measurement and
obstacle sensors, the pose-driven rig camera of the free-camera experiment,
the ground-truth (motion-capture) feature source, the zoom lens and the
occlusion fault, and the assembly of a scenario's feature source from them
and the perception algorithms of :mod:`uam_drake.vision`."""
