"""frtools.train."""
