"""The auv command: runner (auv run / auv launch), tools, reports and config/."""
