"""Tracking control: chopsticks kinematics, reference maneuvers, the tracking task and PPO."""
