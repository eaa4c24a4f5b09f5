"""A small synthetic dataset root shared by test_cache.py and test_dataset.py.

Three synthetic sequences of 45 s (real ROS1 bags with known truth, ``helmetposer_data.
synthetic``) are generated and prepared once per test session into the session's base temp
directory; a file lock makes the two test modules (each with its own session fixture) share
one copy. Each test module wraps :func:`build_root` in its own session fixture. Tests that
modify files copy the root first (:func:`copy_root`).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from filelock import FileLock

#: Training sequences A_w and B_r, test sequence D_w (a custom protocol, so a few short
#: sequences are enough).
SEQUENCES = ("A_w", "B_r", "D_w")
PROTOCOL = "train=A_w,B_r;test=D_w"
DURATION_S = 45.0
SEED = 3


def build_root(base: Path) -> Path:
    """Generate and prepare the synthetic root under ``base`` (once; later calls reuse it)."""
    from helmetposer_data.cache import convert_bag
    from helmetposer_data.synthetic import generate_dataset

    root = base / "helmetposer_synthetic_root"
    with FileLock(str(root) + ".lock"):
        marker = root / ".complete"
        if not marker.exists():
            generate_dataset(root / "raw", SEQUENCES, duration_s=DURATION_S, seed=SEED)
            for seq in SEQUENCES:
                convert_bag(root / "raw" / f"{seq}.bag", root / "prepared" / f"{seq}.h5")
            marker.touch()
    return root


def copy_root(root: Path, dest: Path, *, prepared: bool = True) -> Path:
    """Copy the shared root (raw bags, and prepared files when asked) to ``dest``."""
    shutil.copytree(root / "raw", dest / "raw")
    if prepared:
        (dest / "prepared").mkdir(parents=True)
        for h5 in (root / "prepared").glob("*.h5"):
            shutil.copy2(h5, dest / "prepared" / h5.name)
    return dest
