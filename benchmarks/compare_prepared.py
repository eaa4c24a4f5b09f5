"""Compare two prepared dataset roots: every array, attribute and survey, file by file.

For a change that must not change the results (a speed-up): prepare the same raw bags into
two roots with the old and the new code, then

    python benchmarks/compare_prepared.py ROOT_OLD ROOT_NEW [--rtol 1e-12]

walks every ``prepared/<fingerprint>/*.h5`` of ``ROOT_OLD`` and its twin in ``ROOT_NEW``
(every dataset of every group, every attribute; the JSON attributes parsed and compared
number by number) and every ``survey/*.survey.json``. Arrays must have the same shape and
dtype and be identical (NaN where NaN), or, for floats, equal to ``--rtol`` relative (scaled
by the array's largest magnitude); the first kind is reported "identical", the second
"close" with the largest difference. Attributes that name a build and not its content
(``created``, ``build_id``, the bag's path and mtime, the cache key that digests them) are
skipped, and a ``path`` inside a JSON attribute is compared by its file name. Exit status
0 when everything matches, 1 otherwise (each mismatch is printed).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np

#: Attributes that identify a build (when, which path), not what it computed.
SKIPPED_ATTRS = frozenset({"created", "build_id", "source_bag_path", "source_bag_mtime_ns"})


class Tally:
    """Counts of identical / close / different items and the largest relative difference."""

    def __init__(self, rtol: float) -> None:
        self.rtol = rtol
        self.identical = 0
        self.close = 0
        self.different: list[str] = []
        self.worst = 0.0
        self.worst_where = ""

    def array(self, where: str, a: np.ndarray, b: np.ndarray) -> None:
        """Compare two arrays (shape, dtype, values)."""
        if a.shape != b.shape or a.dtype != b.dtype:
            self.different.append(f"{where}: {a.shape} {a.dtype} vs {b.shape} {b.dtype}")
            return
        if a.dtype.kind not in "fc":
            if np.array_equal(a, b):
                self.identical += 1
            else:
                self.different.append(f"{where}: {int((a != b).sum())} elements differ")
            return
        if np.array_equal(a, b, equal_nan=True):
            self.identical += 1
            return
        nan_a, nan_b = np.isnan(a), np.isnan(b)
        if not np.array_equal(nan_a, nan_b):
            self.different.append(f"{where}: NaN at different places")
            return
        fa, fb = a[~nan_a], b[~nan_b]
        if not np.array_equal(np.isinf(fa), np.isinf(fb)) or not np.array_equal(
            fa[np.isinf(fa)], fb[np.isinf(fb)]
        ):
            self.different.append(f"{where}: inf at different places")
            return
        fin = np.isfinite(fa)
        scale = max(float(np.abs(fa[fin]).max(initial=0.0)), 1e-300)
        rel = float(np.abs(fa[fin] - fb[fin]).max(initial=0.0)) / scale
        self.scalar_rel(where, rel)

    def scalar_rel(self, where: str, rel: float) -> None:
        """Record a relative difference: close within ``rtol``, else different."""
        if rel > self.worst:
            self.worst, self.worst_where = rel, where
        if rel <= self.rtol:
            self.close += 1
        else:
            self.different.append(f"{where}: relative difference {rel:.2e}")

    def value(self, where: str, a: object, b: object) -> None:
        """Compare two parsed JSON values (numbers to ``rtol``, the rest exactly)."""
        if isinstance(a, dict) and isinstance(b, dict):
            if a.keys() != b.keys():
                self.different.append(f"{where}: keys {sorted(a.keys() ^ b.keys())} differ")
                return
            for key in a:
                self.value(f"{where}.{key}", a[key], b[key])
        elif isinstance(a, list) and isinstance(b, list):
            if len(a) != len(b):
                self.different.append(f"{where}: length {len(a)} vs {len(b)}")
                return
            for i, (x, y) in enumerate(zip(a, b, strict=True)):
                self.value(f"{where}[{i}]", x, y)
        elif _is_float(a) and _is_float(b):
            x, y = float(a), float(b)  # type: ignore[arg-type]
            if x == y or (math.isnan(x) and math.isnan(y)):
                self.identical += 1
            else:
                self.scalar_rel(where, abs(x - y) / max(abs(x), abs(y), 1e-300))
        elif a == b and type(a) is type(b):
            self.identical += 1
        elif where.endswith(".path") and isinstance(a, str) and isinstance(b, str):
            # The bag's path names the root, not the content: its file name must match.
            if Path(a).name == Path(b).name:
                self.identical += 1
            else:
                self.different.append(f"{where}: {a!r} vs {b!r}")
        else:
            self.different.append(f"{where}: {a!r} vs {b!r}")


def _is_float(x: object) -> bool:
    return isinstance(x, float | int | np.floating | np.integer) and not isinstance(x, bool)


def _attr(value: object) -> object:
    """An HDF5 attribute as plain Python: JSON strings parsed, arrays as lists."""
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str):
        try:
            return json.loads(value)
        except ValueError:
            return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _objects(h5: h5py.File) -> Iterator[tuple[str, h5py.Group | h5py.Dataset]]:
    yield "/", h5
    found: list[tuple[str, h5py.Group | h5py.Dataset]] = []
    h5.visititems(lambda name, obj: found.append((name, obj)))
    yield from found


def compare_file(tally: Tally, old: Path, new: Path) -> None:
    """Compare one prepared file with its twin."""
    with h5py.File(old, "r") as a, h5py.File(new, "r") as b:
        names_a = {name for name, _ in _objects(a)}
        names_b = {name for name, _ in _objects(b)}
        if names_a != names_b:
            tally.different.append(f"{old.name}: objects {sorted(names_a ^ names_b)} differ")
        for name, obj in _objects(a):
            if name not in names_b:
                continue
            other = b[name]
            where = f"{old.name}:{name}"
            keys = (set(obj.attrs) | set(other.attrs)) - SKIPPED_ATTRS
            if name == "/":
                keys -= {"cache_key"}  # digests the bag's path and mtime
            for key in sorted(keys):
                if key not in obj.attrs or key not in other.attrs:
                    tally.different.append(f"{where}@{key}: only in one file")
                    continue
                tally.value(f"{where}@{key}", _attr(obj.attrs[key]), _attr(other.attrs[key]))
            if isinstance(obj, h5py.Dataset):
                tally.array(where, obj[()], other[()])


def _slots(root: Path) -> list[Path]:
    return sorted(p for p in (root / "prepared").iterdir() if p.is_dir())


def compare_roots(old: Path, new: Path, rtol: float) -> Tally:
    """Compare every prepared file and survey of ``old`` with ``new``."""
    tally = Tally(rtol)
    slots = _slots(old)
    if not slots:
        tally.different.append(f"{old}: no prepared/<fingerprint>/ folder")
    for slot in slots:
        twin = new / "prepared" / slot.name
        files = sorted(slot.glob("*.h5"))
        twins = sorted(p.name for p in twin.glob("*.h5"))
        if [p.name for p in files] != twins:
            tally.different.append(f"{slot.name}: files {[p.name for p in files]} vs {twins}")
        for path in files:
            if (twin / path.name).exists():
                compare_file(tally, path, twin / path.name)
        for path in sorted((slot / "survey").glob("*.json")):
            other = twin / "survey" / path.name
            if not other.exists():
                tally.different.append(f"{path.name}: missing in {twin}")
                continue
            data_a, data_b = json.loads(path.read_text()), json.loads(other.read_text())
            for data in (data_a, data_b):  # the bag's mtime names the copy, not its content
                if isinstance(data.get("bag"), dict):
                    data["bag"].pop("mtime_ns", None)
            tally.value(path.name, data_a, data_b)
    return tally


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path, help="root prepared with the old code")
    parser.add_argument("new", type=Path, help="root prepared with the new code")
    parser.add_argument("--rtol", type=float, default=1e-12, help="relative tolerance")
    args = parser.parse_args()
    tally = compare_roots(args.old, args.new, args.rtol)
    for line in tally.different:
        print("DIFFERENT", line)
    print(
        f"{tally.identical} identical, {tally.close} close (<= {args.rtol:g} relative), "
        f"{len(tally.different)} different; largest relative difference {tally.worst:.2e}"
        + (f" at {tally.worst_where}" if tally.worst_where else "")
    )
    return 1 if tally.different else 0


if __name__ == "__main__":
    sys.exit(main())
