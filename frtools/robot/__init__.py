"""frtools.robot."""
