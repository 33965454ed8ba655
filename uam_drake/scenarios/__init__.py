"""Scenario files shipped with uam_drake (``*.yaml``); see uam_drake.scenario."""
