"""The plant half: the UAM MultibodyPlant, attitude loop, arm servos, camera and sensors."""
