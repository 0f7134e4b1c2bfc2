"""`python -m frtools` runs the CLI."""

from frtools.cli import main

main()
