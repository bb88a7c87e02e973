"""The vehicle's inner loop: attitude control and the mixer (DESIGN 3.3, 5.3)."""
