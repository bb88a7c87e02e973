"""Missions: the file format, trajectories and the disturbance schedule (DESIGN 6–7)."""
