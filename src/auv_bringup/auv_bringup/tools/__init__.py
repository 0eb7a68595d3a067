"""Everyday ROS tools: topic, param, bag, report."""
