"""sim_steer: the simulated vehicle (and the world's clock), steered over a pty like the real module."""
