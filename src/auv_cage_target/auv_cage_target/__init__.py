"""Heaving recovery-cage motion (sea state, ship RAO, tether) and its node."""
