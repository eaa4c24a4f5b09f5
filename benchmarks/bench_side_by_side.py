"""Speed of this tree against another checkout, measured side by side (ratios, not absolutes).

The shared 2-core box runs other jobs, so an absolute time says little: this runs the same
measurement with the other tree's code and with this tree's, alternately (``--rounds``), each
in its own process with one BLAS thread, and reports the ratio of each round. Make the other
tree with ``git worktree add --detach /tmp/old <commit>``.

Ground truth (default): ``read_sequence`` of each ``--sequences`` bag of ``ROOT/raw``, then
per recording what prepare computes, both IMUs: ``SurveyedRecording(imu, vicon,
config).ground_truth()`` (with ``vicon_front=groundtruth.vicon_front(vicon, config)`` where the
tree has it), best of ``--repeat``, mean over the sequences.

Bag read (``--read``): prepare's ``read_sequence`` of each ``--sequences`` bag (both IMUs
and the Vicon), best of ``--repeat`` after a warm-up read, mean over the bags.

Prepare (``--prepare``): ``prepare_root`` of every raw bag of ``ROOT`` (first preparation:
the slot's surveys deleted, ``force=True``, ``--workers`` processes) into ``ROOT/old`` and
``ROOT/new`` (the raw bags hard-linked), alternately, wall time and the CPU time (user + sys)
of the process and its workers; then ``compare_prepared.py`` of the two.

Usage:
    python benchmarks/bench_side_by_side.py /tmp/old --root /tmp/bench30 [--rounds 3]
    python benchmarks/bench_side_by_side.py /tmp/old --root /tmp/bench30 --prepare --rounds 2
    python benchmarks/bench_side_by_side.py /tmp/old --root /tmp/bench30 --read --repeat 5

``ROOT/raw`` must hold the bags (``python benchmarks/bench_dataset.py --root ROOT`` or
``python -m helmetposer_data.synthetic`` makes them).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]

_GT_CHILD = r"""
import json, os, sys, time
from pathlib import Path
from helmetposer_data import groundtruth as gt
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.prepare.survey import _read
bags, repeat = [Path(b) for b in sys.argv[1].split(",")], int(sys.argv[2])
config, shared_of = GroundTruthConfig(), getattr(gt, "vicon_front", None)
best = []
for bag in bags:
    recorded, times = _read(bag), []
    for _ in range(repeat):
        started = time.perf_counter()
        kwargs = {}
        if shared_of is not None:
            kwargs["vicon_front"] = shared_of(recorded.vicon, config)
        for imu in recorded.imus.values():
            gt.SurveyedRecording(imu, recorded.vicon, config, **kwargs).ground_truth()
        times.append(time.perf_counter() - started)
    best.append(min(times))
print(json.dumps({"seconds": sum(best) / len(best), "load": os.getloadavg()[0]}))
"""

_READ_CHILD = r"""
import json, os, sys, time
from pathlib import Path
from helmetposer_data.prepare.survey import _read
bags, repeat = [Path(b) for b in sys.argv[1].split(",")], int(sys.argv[2])
best = []
for bag in bags:
    _read(bag)  # the page cache and the imports warm
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        _read(bag)
        times.append(time.perf_counter() - started)
    best.append(min(times))
print(json.dumps({"seconds": sum(best) / len(best), "load": os.getloadavg()[0]}))
"""

_PREPARE_CHILD = r"""
import json, os, resource, shutil, sys, time
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import prepare_root
root, workers = DatasetRoot(sys.argv[1]), int(sys.argv[2])
ids = sorted(p.stem for p in root.raw_dir.glob("*.bag"))
shutil.rmtree(root.survey(ids[0], GroundTruthConfig()).parent, ignore_errors=True)
def cpu():
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime
started, cpu0 = time.perf_counter(), cpu()
results = prepare_root(root.path, ids, workers=workers, force=True, progress=False)
seconds, cpu_s = time.perf_counter() - started, cpu() - cpu0
failed = [r.sequence_id for r in results if r.error]
load = os.getloadavg()[0]
print(json.dumps({"seconds": seconds, "cpu": cpu_s, "load": load, "n": len(ids), "failed": failed}))
"""


def _run(tree: Path, code: str, *args: str) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[name] = "1"
    out = subprocess.run(
        [sys.executable, "-c", code, *args],
        env=env,
        cwd=str(tree),
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _link_raw(root: Path, dest: Path) -> Path:
    raw = dest / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    for path in sorted((root / "raw").glob("*.bag")):
        if not (raw / path.name).exists():
            os.link(path, raw / path.name)
    return dest


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path, help="the other checkout (e.g. a git worktree)")
    parser.add_argument("--root", type=Path, required=True, help="root whose raw/ holds bags")
    parser.add_argument("--sequences", default="A_w,D_r,G_c", help="bags timed (ground truth)")
    parser.add_argument("--repeat", type=int, default=3, help="best of N per bag")
    parser.add_argument("--rounds", type=int, default=3, help="old/new alternations")
    parser.add_argument("--prepare", action="store_true", help="time prepare_root instead")
    parser.add_argument("--read", action="store_true", help="time the bag read instead")
    parser.add_argument("--workers", type=int, default=2, help="prepare processes")
    args = parser.parse_args()
    trees = {"old": args.old.resolve(), "new": HERE}
    ratios = []
    for round_ in range(args.rounds):
        got = {}
        for name, tree in trees.items():
            if args.prepare:
                dest = _link_raw(args.root, args.root / name)
                got[name] = _run(tree, _PREPARE_CHILD, str(dest), str(args.workers))
            else:
                bags = ",".join(
                    str(args.root / "raw" / f"{s}.bag") for s in args.sequences.split(",")
                )
                child = _READ_CHILD if args.read else _GT_CHILD
                got[name] = _run(tree, child, bags, str(args.repeat))
        ratio = got["old"]["seconds"] / got["new"]["seconds"]
        ratios.append(ratio)
        what = "prepare" if args.prepare else "ground truth per sequence (both IMUs)"
        what = "bag read per sequence" if args.read and not args.prepare else what
        cpu = ""
        if "cpu" in got["old"]:  # prepare: the CPU time of the process and its workers
            cpu = (
                f"; CPU old {got['old']['cpu']:.1f} s, new {got['new']['cpu']:.1f} s: "
                f"{got['old']['cpu'] / got['new']['cpu']:.2f}x"
            )
        print(
            f"round {round_ + 1}: {what}: old {got['old']['seconds']:.3f} s (load "
            f"{got['old']['load']:.1f}), new {got['new']['seconds']:.3f} s (load "
            f"{got['new']['load']:.1f}): {ratio:.2f}x{cpu}"
        )
    print(
        f"ratio old/new: min {min(ratios):.2f}x, max {max(ratios):.2f}x over {len(ratios)} rounds"
    )
    if args.prepare:
        compare = HERE / "benchmarks" / "compare_prepared.py"
        return subprocess.call(
            [sys.executable, str(compare), str(args.root / "old"), str(args.root / "new")]
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
