"""Tasks on the env core and their trainer: the grip-maneuver tracking task (rewards as named
terms, observations, termination) and the pure PPO trainer on brax.training pieces."""
