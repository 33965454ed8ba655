"""The simulated station: the UAM MultibodyPlant, the attitude loop, the
arm servos and the station builder (:mod:`.station`), which adds the
simulated sensors of :mod:`uam_drake.sensors`."""
