"""The grip stage's data and solvers: gripping styles, the jittable hand FK and grip-pose IK, pose
records and hold checks, the open-close maneuvers, the hand's opening motion and GP-UCB (the
BO loop that trains policies is a job: ``mjx_chop.jobs.grip``)."""
