"""Runner (auv run / auv launch), offline simulation, tools and reports."""
