"""Wind, payloads and faults acting on the simulated vehicle (DESIGN 5.2)."""
