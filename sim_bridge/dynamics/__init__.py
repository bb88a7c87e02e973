"""Vehicle dynamics: pure, deterministic models integrated with explicit steps."""
