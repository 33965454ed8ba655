"""The controller half: the UIBVS servo laws and estimators, the task
hierarchy and its tasks, the task-priority controller and the mission
supervisor."""
