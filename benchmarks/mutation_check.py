"""Mutation check: break a headline figure on purpose and see the named tests fail (issue 18).

Each mutation (``tests/support/mutations.py``, activated through ``HELMETPOSER_MUTATION``)
runs the named test files in a fresh pytest process; the check passes when every named test
fails under it (and, for ``labels``, at least five tests overall). Without the variable the
same tests pass (run them plainly to see that).

Usage::

    python benchmarks/mutation_check.py            # all four mutations
    python benchmarks/mutation_check.py labels     # one of them
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: mutation -> (test files to run, test ids that must fail (prefix match), least failures)
CHECKS: dict[str, tuple[list[str], list[str], int]] = {
    "labels": (
        ["tests/test_realistic_twin.py", "tests/test_independent_labels.py"],
        [
            "tests/test_realistic_twin.py::test_labels_match_the_delivered_truth",
            "tests/test_independent_labels.py::test_twin_labels_and_gtsam_match_the_truth",
        ],
        5,
    ),
    "time_offset": (
        [
            "tests/test_calibration.py",
            "tests/test_realistic_twin.py::test_tilt_and_drift_match_the_simulation",
        ],
        [
            "tests/test_calibration.py::test_twin_calibration_recovers_the_simulated_mounting",
            "tests/test_realistic_twin.py::test_tilt_and_drift_match_the_simulation",
        ],
        1,
    ),
    "truth_rows": (
        ["tests/test_truth_rows.py"],
        ["tests/test_truth_rows.py::test_truth_rows_are_the_twins_truth_of_each_window"],
        1,
    ),
    "se_dof": (
        ["tests/test_intrinsics_honest.py"],
        [
            "tests/test_intrinsics_honest.py::"
            "test_block_jackknife_covers_the_truth_where_two_blocks_carry_the_excitation"
        ],
        1,
    ),
}


def run(mutation: str) -> tuple[bool, list[str]]:
    """Run one mutation; returns (check passed, the failed test ids)."""
    files, must_fail, least = CHECKS[mutation]
    env = {**os.environ, "HELMETPOSER_MUTATION": mutation}
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf", *files],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    failed = re.findall(r"^FAILED (\S+)", proc.stdout, flags=re.MULTILINE)
    caught = all(any(f.startswith(name) for f in failed) for name in must_fail)
    return caught and len(failed) >= least, failed


def main(argv: list[str]) -> int:
    """Run the mutations named in ``argv`` (all by default); 1 if one went unnoticed."""
    names = argv or list(CHECKS)
    ok = True
    for name in names:
        passed, failed = run(name)
        ok &= passed
        print(f"{name}: {'caught' if passed else 'NOT CAUGHT'}, {len(failed)} tests failed")
        for test in failed:
            print(f"    {test}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
