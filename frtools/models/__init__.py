"""frtools.models."""
