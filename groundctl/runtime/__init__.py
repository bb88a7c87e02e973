"""The offboard runtime: control loop, guard, flight (DESIGN 6)."""
