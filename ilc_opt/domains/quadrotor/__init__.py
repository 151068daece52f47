"""The quadrotor domain."""
