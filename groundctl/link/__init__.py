"""The MAVSDK link to the vehicle (DESIGN 6)."""
