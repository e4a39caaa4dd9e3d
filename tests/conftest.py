"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

#: Real INTERACTION files, read in place (never copied into the repository).
INTERACTION_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "interaction"


@pytest.fixture(scope="session")
def interaction_root() -> Path:
    """``../shared/interaction`` (holds ``DR-v1_0/`` and ``v1_2/``); skips the test if absent."""
    if not INTERACTION_ROOT.is_dir():
        pytest.skip(f"real INTERACTION files not found at {INTERACTION_ROOT}")
    return INTERACTION_ROOT
