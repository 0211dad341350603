"""The motion planner (paper §6): grasp metric and particle swarm, configuration and reachability
networks, analytic arm IK, Bézier/slerp trajectory optimization, throws, the jitted planner."""
