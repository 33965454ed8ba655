"""The mission application: the controller half and the mission diagram
(:mod:`.diagram`) and its output writer (:mod:`.outputs`)."""
