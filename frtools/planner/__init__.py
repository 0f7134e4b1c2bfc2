"""frtools.planner."""
