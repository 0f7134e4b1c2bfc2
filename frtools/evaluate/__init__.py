"""frtools.evaluate."""
