"""``uam-drake deploy``: the controller half flown against the hardware
station (:mod:`.deploy`)."""
