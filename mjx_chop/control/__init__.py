"""Tasks on the env core and their trainer: the grip-maneuver tracking task (``tracking``: rewards
as named terms, observations, termination), object relocation along planned trajectories
(``relocation``), the hand's physical opening motion (``opening``) and the pure PPO trainer on
brax.training pieces (``ppo``)."""
