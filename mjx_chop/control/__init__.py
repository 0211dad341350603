"""Tasks on the env core and their trainer: the grip-maneuver tracking task (``tracking``: rewards
as named terms, observations, termination), object relocation along planned trajectories
(``relocation``), the hand's physical opening motion (``opening``) and the pure PPO trainer on
brax.training pieces (``ppo``)."""
import mjx_chop

# before any module of this package imports brax or mujoco.mjx: no "Failed to import warp" lines
mjx_chop.import_mjx_quietly()
