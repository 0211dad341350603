"""Gripping styles and (later) the grip-pose IK, open-close maneuvers and Bayesian optimization."""
