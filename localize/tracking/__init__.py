"""Tracking a moving camera: the particle filter, its models, ``lwb track``'s inputs and
loop, trajectories and their metrics."""
