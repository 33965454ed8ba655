"""The controller half: servo laws and estimators (and, later, the task-priority controller and mission)."""
