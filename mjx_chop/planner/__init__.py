"""The motion planner (paper §6): arm IK so far; grasping model and trajectories to come (issue 5)."""
