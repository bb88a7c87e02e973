"""Flight logs and metrics (DESIGN 6)."""
