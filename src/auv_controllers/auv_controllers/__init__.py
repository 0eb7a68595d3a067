"""LQ servo and sliding-mode depth autopilot and its node."""
