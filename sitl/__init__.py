"""Quadrotor SITL after the paper "Optimal Kalman Filter for state estimation of a quadrotor UAV"."""
__version__ = "0.1.0"
