"""Logs to Parquet sample tables (docs/format.md, section 5): the readers every later stage uses.

Building lives in `frtools.dataset.build` (build_dataset; its BuildOptions in
`frtools.dataset.options`), the summary in `frtools.dataset.inspect`; both are left out of this
namespace so that reading a dataset does not import the log-reading stack.
"""

from __future__ import annotations

from frtools.dataset.io import load_manifest, read_manifest, read_perception, read_split
from frtools.dataset.manifest import Manifest
from frtools.dataset.schema import PERCEPTION, SAMPLES, as_numpy

__all__ = ["PERCEPTION", "SAMPLES", "Manifest", "as_numpy", "load_manifest", "read_manifest",
           "read_perception", "read_split"]
