"""Every random choice in frtools goes through here, so that a seed reproduces a run."""

from __future__ import annotations

import hashlib

import numpy as np


def derive_seed(*parts: object) -> int:
    """A stable 63-bit seed from any printable parts (cohort, split, index, ...).

    Stable across processes and Python versions, unlike hash().
    """
    text = "\x1f".join(str(p) for p in parts).encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:8], "little") >> 1


def rng(*parts: object) -> np.random.Generator:
    """A numpy Generator seeded from `parts` (see derive_seed)."""
    return np.random.default_rng(derive_seed(*parts))


def seed_torch(seed: int) -> None:
    """Seed torch (CPU and CUDA) and numpy's legacy global state for a training run."""
    import torch

    torch.manual_seed(seed)
    np.random.seed(seed % (2**32))  # noqa: NPY002  the global state other libraries draw from
