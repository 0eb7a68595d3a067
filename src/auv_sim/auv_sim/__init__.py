"""Closed-loop simulation and Monte-Carlo studies of the depth autopilot (core, no ROS, no CLI)."""
