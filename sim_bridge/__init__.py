"""sim_bridge: a simulated PX4 quadrotor — dynamics, disturbances, inner loop, wire protocols."""
