"""frtools: the offline dataset and log-processing toolchain around FutureRay."""

from __future__ import annotations

__version__ = "0.1.0"
