"""Pure-Python quadrotor SITL: dynamics, pad, sensors, simulated pilot, endpoints."""
