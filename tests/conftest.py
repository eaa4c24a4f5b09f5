"""Shared pytest fixtures: the repository on ``sys.path`` and the ``../shared`` test data."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

#: CI and developer machines put ``shared/`` beside the clone; a user's clone has none.
SHARED_DIR = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The ``../shared`` directory beside the checkout; skips the test when it is absent."""
    if not SHARED_DIR.is_dir():
        pytest.skip(
            f"shared test data not found at {SHARED_DIR} (only CI and dev machines have it)"
        )
    return SHARED_DIR


@pytest.fixture(scope="session")
def shared_bags_dir(shared_dir: Path) -> Path:
    """``../shared/data/bags``: real ROS1 bags recorded by real ROS tools; skips when absent."""
    bags = shared_dir / "data" / "bags"
    if not bags.is_dir():
        pytest.skip(f"real test bags not found at {bags}")
    return bags
