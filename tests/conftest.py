"""Shared pytest fixtures: the repository on ``sys.path``, vendored and ``../shared`` test data."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from helmetposer_data.layout import DatasetRoot

REPO_ROOT = Path(__file__).resolve().parents[1]
if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))

#: Environment variable that points the tests at another ``shared/`` directory; set it to a
#: path that does not exist (``HELMETPOSER_SHARED_DIR=/nonexistent``) to run the suite as a
#: user's clone without ``../shared`` does.
SHARED_DIR_ENV = "HELMETPOSER_SHARED_DIR"

#: CI and developer machines put ``shared/`` beside the clone; a user's clone has none.
SHARED_DIR = Path(os.environ.get(SHARED_DIR_ENV) or REPO_ROOT.parent / "shared")

#: A deliberate fault for the mutation check (tests/support/mutations.py, docs/TESTING.md):
#: loaded only when the variable is set.
if os.environ.get("HELMETPOSER_MUTATION"):
    pytest_plugins = ["tests.support.mutations"]

#: Real ROS1 bags with redistributable licenses, committed with the tests (see SOURCE.md).
VENDORED_BAGS_DIR = REPO_ROOT / "tests" / "data" / "bags"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The ``../shared`` directory beside the checkout; skips the test when it is absent."""
    if not SHARED_DIR.is_dir():
        pytest.skip(
            f"shared test data not found at {SHARED_DIR} (only CI and dev machines have it; "
            f"set {SHARED_DIR_ENV} to point elsewhere)"
        )
    return SHARED_DIR


@pytest.fixture(scope="session")
def shared_bags_dir() -> Path:
    """``../shared/data/bags``: real bags that may not be redistributed (GPL); skips when absent."""
    bags = SHARED_DIR / "data" / "bags"
    if not bags.is_dir():
        pytest.skip(
            f"needs the GPL-3.0 evo bags, which cannot be vendored in tests/data/bags; not "
            f"found at {bags} (only CI and dev machines have ../shared; see {SHARED_DIR_ENV})"
        )
    return bags


@pytest.fixture(scope="session")
def vendored_bags_dir() -> Path:
    """``tests/data/bags``: real ROS1 bags every clone has; a missing folder is an error."""
    if not (VENDORED_BAGS_DIR / "SOURCE.md").is_file():
        pytest.fail(
            f"vendored test bags missing at {VENDORED_BAGS_DIR}: the checkout is incomplete "
            "(restore tests/data/bags from git)"
        )
    return VENDORED_BAGS_DIR


#: The walking recordings of :func:`smooth_walk_bags` (the prepare-order and single-pass tests).
SMOOTH_WALK_IDS = ("A_w", "B_w", "C_w", "D_w", "E_w")


@pytest.fixture(scope="session")
def smooth_walk_bags(tmp_path_factory: pytest.TempPathFactory) -> DatasetRoot:
    """Five 40 s walking twins with version 2's smooth motion, generated once per session.

    Smooth motion makes C_w's lever arm weak (issue 14's order-dependence scenario); with the
    heel strikes and glances of version 3 every recording calibrates itself. Tests copy the
    bags they need into their own roots and never write here.
    """
    from helmetposer_data import layout, synthetic

    source = layout.DatasetRoot(tmp_path_factory.mktemp("smooth_walks"))
    smooth = synthetic.RealismConfig().smooth_motion()
    synthetic.generate_dataset(source, SMOOTH_WALK_IDS, duration_s=40.0, workers=2, realism=smooth)
    return source
