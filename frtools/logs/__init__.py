"""MCAP logs of the contract (docs/format.md, section 4): writing, reading, decoding, checking."""

from __future__ import annotations

from frtools.logs.reader import ChannelInfo, LogContents, read_log
from frtools.logs.writer import LogWriter

__all__ = ["ChannelInfo", "LogContents", "LogWriter", "read_log"]
