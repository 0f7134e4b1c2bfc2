"""frtools.sim."""
