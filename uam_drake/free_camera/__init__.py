"""The free-camera experiment (the paper's Sec. V-A): the diagram
(:mod:`.diagram`) and its output writer (:mod:`.outputs`)."""
