"""The simulated vehicle's motion-capture emission (DESIGN 5.5)."""
