"""Recordings of a run in the formats the field's tools open: ``run.mcap``
written through the Foxglove SDK as the run goes (:mod:`.recorder`), the
camera frames tapped off the diagram (:mod:`.frames`), the well-known
messages built from plain arrays (:mod:`.messages`), reading a recording
back (:mod:`.read`) and its ROS 2 bag (:mod:`.ros2`)."""
