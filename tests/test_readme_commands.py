"""Every ``python -m ...`` line of README.md's ``bash`` blocks has a test here that runs it.

:data:`REGISTRY` maps each README command line (normalised: comment dropped, whitespace
collapsed) to the test that runs it and how fully it runs. The README is read at test time:
a README line without an entry fails :func:`test_every_readme_command_has_a_test`, so a
command added to the README without a test fails CI; an entry whose line left the README
fails too, so the registry follows the README.

The commands run in subprocesses (``sys.executable -m ...``, the checkout first on
``PYTHONPATH``) on tiny inputs in temp folders: a synthetic twin of all 30 sequences of
:data:`DURATION_S` seconds, and small roots of two sequences. No network: the downloader is
pointed (``HELMETPOSER_MIRROR``) at the HTTP server of ``tests/support/http_server.py`` on
127.0.0.1. README placeholders (``DATA``, ``TWIN``, ``~/Downloads``, ``4f77db28d34e``...) are
replaced token by token; speed options appended to a line are listed in its entry.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import runpy
import shlex
import shutil
import subprocess
import sys
from collections.abc import Iterator, Mapping, Sequence
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest

import tests.support.http_server as srv
from helmetposer_data import registry
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.layout import DatasetRoot

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"

#: Seconds per twin sequence: 50 windows of 0.5 s, room for LSTM histories of 8 (train, quickstart).
DURATION_S = 25
#: The two sequences of the small roots (the export line names A_w and D_r).
SMALL = ("A_w", "D_r")
#: Options appended to the baselines' lines so one run takes seconds (tiny networks).
TINY_TRAINING = ("--epochs", "1", "--max-steps-per-epoch", "2", "--threads", "1")


@dataclass(frozen=True)
class Entry:
    """How a README command line is tested.

    Attributes:
        test: Name of the test function in this module that runs the line.
        how: ``"full"``: the line runs as written (placeholders replaced, speed options
            appended, listed in ``note``); ``"reduced"``: it runs with smaller options than
            the README's, the full run being covered by the function-level test in ``note``;
            ``"ci"``: a line CI itself runs (the test suite, the linters).
        note: What is replaced or appended, or where the rest is covered.
    """

    test: str
    how: str
    note: str = ""


REGISTRY: dict[str, Entry] = {
    "python -m baselines.demo": Entry(
        "test_demo_runs_small",
        "reduced",
        "--help only: the demo's smallest run (it has no --history; 32-window histories need "
        "60 s or more per sequence) takes longer than this file's budget (the README's default "
        "run: 90-120 s); the run and its rows: "
        "tests/test_baselines.py::test_demo_end_to_end_on_a_prepared_twin",
    ),
    "python -m ruff check .": Entry("test_ci_lines_are_the_ci_commands", "ci"),
    "python -m mypy": Entry("test_ci_lines_are_the_ci_commands", "ci"),
    "python -m pytest -q -p no:cacheprovider tests": Entry(
        "test_ci_lines_are_the_ci_commands", "ci", "this suite itself"
    ),
    "python -m helmetposer_data.download --root DATA": Entry(
        "test_download_all_from_a_mirror", "full", "HELMETPOSER_MIRROR = the local server"
    ),
    "python -m helmetposer_data.download --root DATA --from-dir ~/Downloads": Entry(
        "test_download_from_dir", "full", "~/Downloads = a folder holding the 30 twin bags"
    ),
    "python -m helmetposer_data.prepare --root DATA --workers 2": Entry(
        "test_prepare_root", "full", "the 30 downloaded twin bags"
    ),
    "python -m helmetposer_data.prepare --root DATA --window-intervals 200": Entry(
        "test_prepare_slots", "full", "a root of 2 sequences"
    ),
    "python -m helmetposer_data.prepare --root DATA --list": Entry(
        "test_prepare_slots", "full", "a root of 2 sequences"
    ),
    "python -m helmetposer_data.prepare --root DATA --remove 4f77db28d34e": Entry(
        "test_prepare_slots", "full", "4f77db28d34e = the fingerprint of the 200-interval slot"
    ),
    "python -m helmetposer_data.prepare --root DATA --intrinsics estimate --corrected-labels": (
        Entry("test_prepare_intrinsics_corrected", "full", "a root of 2 sequences")
    ),
    "python -m helmetposer_data.prepare --bag mine.bag --out mine.h5 --imu-topic imu=/my/imu "
    "--vicon-topic /vrpn/helmet": Entry(
        "test_prepare_own_bag_with_a_custom_vicon_type",
        "full",
        "mine.bag: a twin bag with those topics and a custom Vicon message type; run again "
        "with --acc-unit imu=g --force",
    ),
    "python -m helmetposer_data.synthetic --root TWIN/raw --duration 300": Entry(
        "test_synthetic_twin", "full", "--duration 20 (not 300) --workers 2"
    ),
    "python -m baselines.train --root DATA --model lstm --protocol paper --out runs/lstm": Entry(
        "test_train_and_evaluate",
        "full",
        "+ --quick --history 8 " + " ".join(TINY_TRAINING) + " (a 25 s twin has no run of 33 "
        "valid windows for the default history of 32)",
    ),
    "python -m baselines.evaluate --checkpoint-dir runs/lstm --root DATA": Entry(
        "test_train_and_evaluate", "full", "the checkpoints of the train line"
    ),
    "python -m baselines.tables --root DATA --out tables/ [--quick]": Entry(
        "test_tables_small",
        "reduced",
        "--help only: tables has no --history option and its quick histories (32, 40 windows) "
        "need longer recordings than a test can prepare (all tables --quick: 68 runs, 265 s); "
        "the runs and every table's layout: tests/test_baselines.py::test_tables_quick_layout "
        "and ::test_tables_cli_on_present_data",
    ),
    "python -m helmetposer_data.export --root DATA --format euroc --out euroc/": Entry(
        "test_export_lines", "full", "a root of 2 sequences"
    ),
    "python -m helmetposer_data.export --root DATA --sequences A_w,D_r --imu vectornav "
    "--format tum --out tum/": Entry("test_export_lines", "full", "a root of 2 sequences"),
    "python -m helmetposer_data.export --root DATA --format csv --out csv/ --prepare --force": (
        Entry("test_export_lines", "full", "a root of 2 raw sequences, not prepared before")
    ),
}


# --------------------------------------------------------------------------- README parsing


def _normalise(line: str) -> str:
    """A command as the registry spells it: no trailing comment, single spaces."""
    line = re.sub(r"\s+#.*$", "", line.strip())
    return " ".join(line.split())


def readme_commands(text: str | None = None) -> list[str]:
    """The ``python -m ...`` commands of the README's ``bash`` blocks, normalised, in order.

    A line chaining commands with ``&&`` gives each ``python -m`` part.
    """
    text = README.read_text(encoding="utf-8") if text is None else text
    commands: list[str] = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M):
        for line in block.splitlines():
            for part in _normalise(line).split("&&"):
                part = part.strip()
                if part.startswith("python -m "):
                    commands.append(part)
    return commands


def test_readme_parsing_finds_chained_and_commented_commands() -> None:
    text = (
        "```bash\npython3 -m venv .venv && python -m a.b --x 1   # note\n```\n"
        "```python\npython -m not.this\n```\n```bash\n  python -m c  \n```\n"
    )
    assert readme_commands(text) == ["python -m a.b --x 1", "python -m c"]


def test_every_readme_command_has_a_test() -> None:
    commands = readme_commands()
    assert len(commands) >= 15, "README parsing found too few commands: check the fences"
    missing = [c for c in commands if c not in REGISTRY]
    assert not missing, (
        f"README command lines without a test: {missing}; add a test to {__file__} and an "
        "entry to REGISTRY"
    )
    stale = [c for c in REGISTRY if c not in commands]
    assert not stale, f"REGISTRY lines no longer in README.md (update or remove them): {stale}"
    for command, entry in REGISTRY.items():
        assert callable(globals().get(entry.test)), f"{command!r}: no test {entry.test}"
        assert entry.how in ("full", "reduced", "ci"), entry


def test_ci_lines_are_the_ci_commands() -> None:
    """The test/lint lines are what CI runs; here: their tools exist and the suite is this."""
    for module in ("ruff", "mypy", "pytest"):
        out = _run([sys.executable, "-m", module, "--version"], cwd=REPO)
        assert out.returncode == 0, out.stderr
    assert Path(__file__).parent == REPO / "tests"


# --------------------------------------------------------------------------- running lines


def _env(mirror: str | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.upper().endswith("_PROXY")}
    env.pop("HELMETPOSER_ROOT", None)
    env.pop("HELMETPOSER_MIRROR", None)
    env.update(
        PYTHONPATH=os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")])),
        NO_PROXY="127.0.0.1,localhost",
        OPENBLAS_NUM_THREADS="1",
        OMP_NUM_THREADS="1",
        MPLBACKEND="Agg",
    )
    if mirror:
        env["HELMETPOSER_MIRROR"] = mirror
    return env


def _run(
    argv: Sequence[str], *, cwd: Path, mirror: str | None = None, timeout: float = 300
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        list(argv), cwd=cwd, env=_env(mirror), capture_output=True, text=True, timeout=timeout
    )


@contextlib.contextmanager
def _patched(cwd: Path, env: Mapping[str, str]) -> Iterator[None]:
    """Run in ``cwd`` with the environment ``env``; both restored afterwards."""
    saved_env, saved_cwd = dict(os.environ), Path.cwd()
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    try:
        yield
    finally:
        os.chdir(saved_cwd)
        os.environ.clear()
        os.environ.update(saved_env)


def _run_in_process(
    argv: Sequence[str], *, cwd: Path, mirror: str | None = None
) -> subprocess.CompletedProcess[str]:
    """``python -m MODULE ARGS`` in this process (no interpreter start, no re-import).

    ``helmetposer_data.X`` runs its package's ``__main__`` (what ``python -m`` runs);
    ``baselines.X`` runs ``baselines.cli.main([X, ...])``, the dispatcher that gives the same
    parser (tests/test_commands_once.py checks both forms agree).
    """
    assert argv[0] == "-m"
    module, args = argv[1], list(argv[2:])
    stdout, stderr = io.StringIO(), io.StringIO()
    code: object = 0
    with _patched(cwd, _env(mirror)), redirect_stdout(stdout), redirect_stderr(stderr):
        try:
            if module.startswith("baselines."):
                from baselines.cli import main as baselines_main

                code = baselines_main([module.split(".", 1)[1], *args])
            else:
                saved_argv = sys.argv
                sys.argv = [module, *args]
                try:
                    runpy.run_module(module, run_name="__main__", alter_sys=True)
                finally:
                    sys.argv = saved_argv
        except SystemExit as exc:
            code = exc.code
    code = 0 if code is None else code if isinstance(code, int) else 1
    return subprocess.CompletedProcess(argv, code, stdout.getvalue(), stderr.getvalue())


def run_readme(
    line: str,
    subs: Mapping[str, str | Path],
    *,
    cwd: Path,
    extra: Sequence[str] = (),
    mirror: str | None = None,
    expect: int = 0,
    separate: bool = False,
) -> subprocess.CompletedProcess[str]:
    """Run the README line ``line`` with its placeholder tokens replaced and ``extra`` added.

    In this process by default (:func:`_run_in_process`); ``separate``: as a real
    ``python -m`` subprocess. Fails when ``line`` is no longer in the README (the registry
    must follow it) or when the exit status is not ``expect``.
    """
    assert line in readme_commands(), f"{line!r} is no longer in README.md: update the test"
    tokens = [str(subs.get(t, t)) for t in shlex.split(line) if t != "[--quick]"]
    if "[--quick]" in line:
        tokens.append("--quick")
    assert tokens[:2] == ["python", "-m"]
    if separate:
        out = _run([sys.executable, *tokens[1:], *extra], cwd=cwd, mirror=mirror)
    else:
        out = _run_in_process([*tokens[1:], *extra], cwd=cwd, mirror=mirror)
    assert out.returncode == expect, (
        f"{shlex.join(tokens[1:] + list(extra))} -> {out.returncode}\n"
        f"stdout: {out.stdout[-3000:]}\nstderr: {out.stderr[-3000:]}"
    )
    return out


def _bags(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.bag"))}


def _slot(root: Path, settings: GroundTruthConfig | None = None) -> Path:
    return DatasetRoot(root).prepared(SMALL[0], settings or GroundTruthConfig()).parent


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("readme")


@pytest.fixture(scope="module")
def twin(work: Path) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """README's synthetic line: the twin of all 30 sequences, DURATION_S seconds each."""
    out = run_readme(
        "python -m helmetposer_data.synthetic --root TWIN/raw --duration 300",
        {"TWIN/raw": work / "twin" / "raw", "300": str(DURATION_S)},
        cwd=work,
        extra=("--workers", "2"),
        separate=True,
    )
    return work / "twin" / "raw", out


@pytest.fixture(scope="module")
def mirror(twin: tuple[Path, subprocess.CompletedProcess[str]]) -> Iterator[srv.FakeMirror]:
    """The local HTTP server serving the twin's 30 bags (no manifest: trust on first use)."""
    server = srv.FakeMirror(_bags(twin[0])).start()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def data(work: Path, mirror: srv.FakeMirror) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """README's download line against the local server: DATA/raw with the 30 bags."""
    root = work / "DATA"
    out = run_readme(
        "python -m helmetposer_data.download --root DATA",
        {"DATA": root},
        cwd=work,
        extra=("--no-progress",),
        mirror=mirror.url,
        separate=True,
    )
    return root, out


@pytest.fixture(scope="module")
def prepared_data(
    work: Path, data: tuple[Path, subprocess.CompletedProcess[str]]
) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """README's prepare line on DATA."""
    out = run_readme(
        "python -m helmetposer_data.prepare --root DATA --workers 2",
        {"DATA": data[0]},
        cwd=work,
        extra=("--quiet",),
    )
    return data[0], out


def _small_root(twin_raw: Path, dest: Path, sequences: Sequence[str] = SMALL) -> Path:
    (dest / "raw").mkdir(parents=True)
    for seq in sequences:
        shutil.copy2(twin_raw / f"{seq}.bag", dest / "raw" / f"{seq}.bag")
    return dest


# --------------------------------------------------------------------------- the twin, download


def test_synthetic_twin(twin: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    raw, out = twin
    assert sorted(p.stem for p in raw.glob("*.bag")) == sorted(registry.SEQUENCES)
    assert len(list(raw.glob("*.truth.npz"))) == 30
    assert "wrote 30 sequence(s)" in out.stdout


def test_download_all_from_a_mirror(
    twin: tuple[Path, subprocess.CompletedProcess[str]],
    data: tuple[Path, subprocess.CompletedProcess[str]],
    mirror: srv.FakeMirror,
) -> None:
    root, _ = data
    assert _bags(root / "raw") == mirror.files  # every bag, byte for byte
    assert all(mirror.count(name) == 1 for name in mirror.files)


def test_download_from_dir(work: Path, twin: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    downloads = work / "Downloads"
    downloads.mkdir()
    for bag in twin[0].glob("*.bag"):
        os.link(bag, downloads / bag.name)
    root = work / "from_dir"
    run_readme(
        "python -m helmetposer_data.download --root DATA --from-dir ~/Downloads",
        {"DATA": root, "~/Downloads": downloads},
        cwd=work,
        extra=("--no-progress",),
    )
    assert _bags(root / "raw") == _bags(twin[0])


# --------------------------------------------------------------------------- prepare


def test_prepare_root(prepared_data: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    root, out = prepared_data
    slot = DatasetRoot(root).prepared("A_w", GroundTruthConfig()).parent
    assert sorted(p.stem for p in slot.glob("*.h5")) == sorted(registry.SEQUENCES)
    assert "prepared 30/30 sequences" in out.stdout
    with h5py.File(slot / "D_c.h5") as f:
        assert bool(f.attrs["complete"])


def test_prepare_slots(work: Path, twin: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    root = _small_root(twin[0], work / "slots")
    default, wide = GroundTruthConfig(), GroundTruthConfig(window_intervals=200)
    _run_in_process(
        ["-m", "helmetposer_data.prepare", "--root", str(root), "-q"], cwd=work
    ).check_returncode()
    run_readme(
        "python -m helmetposer_data.prepare --root DATA --window-intervals 200",
        {"DATA": root},
        cwd=work,
        extra=("--quiet",),
    )
    fp_default, fp_wide = _slot(root, default).name, _slot(root, wide).name
    assert fp_default != fp_wide
    for fp in (fp_default, fp_wide):
        assert sorted(p.stem for p in (_slot(root).parent / fp).glob("*.h5")) == sorted(SMALL)
    with h5py.File(_slot(root, wide) / "A_w.h5") as f:
        assert json.loads(f.attrs["config_json"])["window_intervals"] == 200
    listed = run_readme(
        "python -m helmetposer_data.prepare --root DATA --list", {"DATA": root}, cwd=work
    ).stdout
    assert fp_default in listed and fp_wide in listed
    run_readme(
        "python -m helmetposer_data.prepare --root DATA --remove 4f77db28d34e",
        {"DATA": root, "4f77db28d34e": fp_wide},
        cwd=work,
    )
    assert not _slot(root, wide).exists() and (_slot(root, default) / "A_w.h5").is_file()
    listed = run_readme(
        "python -m helmetposer_data.prepare --root DATA --list", {"DATA": root}, cwd=work
    ).stdout
    assert fp_default in listed and fp_wide not in listed


def test_prepare_intrinsics_corrected(
    work: Path, twin: tuple[Path, subprocess.CompletedProcess[str]]
) -> None:
    root = _small_root(twin[0], work / "intrinsics")
    run_readme(
        "python -m helmetposer_data.prepare --root DATA --intrinsics estimate --corrected-labels",
        {"DATA": root},
        cwd=work,
        extra=("--quiet",),
    )
    settings = GroundTruthConfig(intrinsics="estimate", corrected_labels=True)
    for seq in SMALL:
        with h5py.File(DatasetRoot(root).prepared(seq, settings)) as f:
            assert "corrected" in f["imu/livox/windows"], list(f["imu/livox/windows"])


def test_prepare_flags_download_force_gravity(work: Path, mirror: srv.FakeMirror) -> None:
    """``--download`` fetches missing bags (local server), ``--gravity`` picks its own slot,
    ``--force`` rebuilds an up-to-date file."""
    root = work / "flags"
    base = ["-m", "helmetposer_data.prepare", "--root", str(root), "-q"]
    argv = [*base, "--sequences", "A_w", "--download", "--gravity", "9.80665"]
    first = _run_in_process(argv, cwd=work, mirror=mirror.url)
    assert first.returncode == 0, first.stderr
    assert (root / "raw" / "A_w.bag").read_bytes() == mirror.files["A_w.bag"]
    path = DatasetRoot(root).prepared("A_w", GroundTruthConfig(gravity=9.80665))
    assert path.parent != _slot(root) and path.is_file()
    with h5py.File(path) as f:
        build = f.attrs["build_id"]
        assert json.loads(f.attrs["config_json"])["gravity"] == 9.80665
    again = _run_in_process([*base, "--sequences", "A_w", "--gravity", "9.80665"], cwd=work)
    assert again.returncode == 0, again.stderr
    with h5py.File(path) as f:
        assert f.attrs["build_id"] == build  # up to date: kept
    forced = _run_in_process(
        [*base, "--sequences", "A_w", "--gravity", "9.80665", "--force"], cwd=work
    )
    assert forced.returncode == 0, forced.stderr
    with h5py.File(path) as f:
        assert f.attrs["build_id"] != build  # rebuilt


# --------------------------------------------------------------------------- your own bag

#: A Vicon message type of one's own (not in any ROS distribution): a stamp, a field before
#: the pose, and ``position`` / ``orientation`` by name, as README promises to read.
CUSTOM_TYPE = "vrpn_helmet/msg/HelmetPose"
CUSTOM_MSG = """
std_msgs/Header header
uint32 quality
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
"""
OWN_TOPICS = {"livox": "/my/imu", "vicon": "/vrpn/helmet"}


def _with_custom_vicon(src: Path, dest: Path, topic: str) -> Path:
    """Copy the bag ``src`` with the PoseStamped ``topic`` re-encoded as CUSTOM_TYPE."""
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(CUSTOM_MSG, CUSTOM_TYPE))
    types = store.types
    with Reader(src) as reader, Writer(dest) as writer:
        conns = {
            c.id: writer.add_connection(
                c.topic, CUSTOM_TYPE if c.topic == topic else c.msgtype, typestore=store
            )
            for c in reader.connections
        }
        for conn, stamp, raw in reader.messages():
            if conn.topic == topic:
                pose = store.deserialize_ros1(raw, conn.msgtype)
                msg = types[CUSTOM_TYPE](pose.header, 7, pose.pose.position, pose.pose.orientation)
                raw = store.serialize_ros1(msg, CUSTOM_TYPE)
            writer.write(conns[conn.id], stamp, raw)
    return dest


@pytest.fixture(scope="module")
def own_bag(work: Path) -> tuple[Path, Path, Path]:
    """(mine.bag with the custom Vicon type, the same recording as PoseStamped, its truth)."""
    from helmetposer_data.synthetic import generate_sequence

    paths = generate_sequence(
        work / "own_src", "C_w", duration_s=DURATION_S, seed=11, topics=OWN_TOPICS
    )
    (work / "own").mkdir()
    mine = _with_custom_vicon(paths.bag, work / "own" / "mine.bag", OWN_TOPICS["vicon"])
    return mine, paths.bag, paths.truth


def test_convert_bag_reads_a_custom_vicon_type(own_bag: tuple[Path, Path, Path]) -> None:
    """README: ``convert_bag(bag, out, imu_topics=..., vicon_topic=...)`` on a custom type.

    Reference: the same recording written as ``PoseStamped`` (read by the tested standard
    path): the custom type must give the same poses and the same file contents, and the
    calibration must be the twin's (a swapped quaternion order would be tens of degrees off).
    """
    from helmetposer_data import bag, convert_bag, open_sequence
    from helmetposer_data.cache.build import GravityWarning

    mine, standard, _ = own_bag
    vicon = bag.read_vicon(mine, OWN_TOPICS["vicon"])
    assert vicon.msg_type == CUSTOM_TYPE
    reference = bag.read_vicon(standard, OWN_TOPICS["vicon"])
    np.testing.assert_array_equal(vicon.p, reference.p)
    np.testing.assert_array_equal(vicon.q_wxyz, reference.q_wxyz)

    topics = {"imu": OWN_TOPICS["livox"]}
    out = mine.parent / "convert" / "mine.h5"
    ref_out = mine.parent / "convert" / "standard.h5"
    # The README's call sets no gravity: the user is told which one was used and how to set it.
    with pytest.warns(GravityWarning, match=r"gravity 9\.781 m/s\^2 used for mine"):
        seq = open_sequence(convert_bag(mine, out, imu_topics=topics, vicon_topic="/vrpn/helmet"))
    with pytest.warns(GravityWarning, match="GroundTruthConfig"):
        ref = open_sequence(
            convert_bag(standard, ref_out, imu_topics=topics, vicon_topic="/vrpn/helmet")
        )
    imu, ref_imu = seq.imu("imu"), ref.imu("imu")
    np.testing.assert_array_equal(imu.bias_acc, ref_imu.bias_acc)
    np.testing.assert_array_equal(imu.bias_gyro, ref_imu.bias_gyro)


def test_prepare_own_bag_with_a_custom_vicon_type(
    work: Path, own_bag: tuple[Path, Path, Path]
) -> None:
    mine = own_bag[0]
    line = (
        "python -m helmetposer_data.prepare --bag mine.bag --out mine.h5 --imu-topic "
        "imu=/my/imu --vicon-topic /vrpn/helmet"
    )
    run_readme(line, {}, cwd=mine.parent)
    with h5py.File(mine.parent / "mine.h5") as f:
        topics = json.loads(f.attrs["topics_json"])
        assert topics["imu"] == {"imu": "/my/imu"} and topics["vicon"] == "/vrpn/helmet"
        assert topics["acc_units"] == {"imu": "auto"}
        assert f["imu/imu"].attrs["acc_unit_detected"] == "g"  # the twin's Livox records in g
    run_readme(line, {}, cwd=mine.parent, extra=("--acc-unit", "imu=g", "--force"))
    with h5py.File(mine.parent / "mine.h5") as f:
        assert json.loads(f.attrs["topics_json"])["acc_units"] == {"imu": "g"}
    bad = run_readme(line, {}, cwd=mine.parent, extra=("--acc-unit", "imu"), expect=2)
    assert "NAME=VALUE" in bad.stderr


# --------------------------------------------------------------------------- export


def test_export_lines(work: Path, twin: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    root = _small_root(twin[0], work / "export")
    run_readme(
        "python -m helmetposer_data.export --root DATA --format csv --out csv/ --prepare --force",
        {"DATA": root, "csv/": work / "csv"},
        cwd=work,
    )
    for seq in SMALL:
        assert (work / "csv" / seq / "samples.csv").is_file()
        assert (work / "csv" / seq / "windows.csv").is_file()
    run_readme(
        "python -m helmetposer_data.export --root DATA --format euroc --out euroc/",
        {"DATA": root, "euroc/": work / "euroc"},
        cwd=work,
    )
    for seq in SMALL:
        mav = work / "euroc" / seq / "mav0"
        assert (mav / "imu0" / "data.csv").is_file()
        assert (mav / "state_groundtruth_estimate0" / "data.csv").is_file()
    run_readme(
        "python -m helmetposer_data.export --root DATA --sequences A_w,D_r --imu vectornav "
        "--format tum --out tum/",
        {"DATA": root, "tum/": work / "tum"},
        cwd=work,
    )
    for seq in SMALL:
        rows = np.loadtxt(work / "tum" / f"{seq}.tum", ndmin=2)
        assert rows.shape[1] == 8
        np.testing.assert_allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0, atol=1e-9)


# --------------------------------------------------------------------------- the dataset


def test_dataset_download_true_then_prepare(
    work: Path, mirror: srv.FakeMirror, monkeypatch: pytest.MonkeyPatch
) -> None:
    """README: ``HelmetPoserDataset(root, ..., download=True)`` fetches and prepares."""
    from helmetposer_data import HelmetPoserDataset, SampleSettings

    monkeypatch.setenv("HELMETPOSER_MIRROR", mirror.url)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    for var in ("HTTP_PROXY", "HTTPS_PROXY", "http_proxy", "https_proxy", "ALL_PROXY"):
        monkeypatch.delenv(var, raising=False)
    root = work / "dataset"
    protocol = "train=A_w;test=D_r"
    train = HelmetPoserDataset(
        root, "train", protocol=protocol, sample=SampleSettings("preintegration"), download=True
    )
    assert (root / "raw" / "A_w.bag").read_bytes() == mirror.files["A_w.bag"]
    assert not (root / "raw" / "D_r.bag").exists()  # only what the split needs
    assert DatasetRoot(root).prepared("A_w", GroundTruthConfig()).is_file()
    assert len(train) > 0
    _, y = train[0]
    assert y.shape[-1] == 6 and bool(np.isfinite(y.numpy()).all())


# --------------------------------------------------------------------------- baselines


def test_train_and_evaluate(
    work: Path, prepared_data: tuple[Path, subprocess.CompletedProcess[str]]
) -> None:
    root = prepared_data[0]
    runs = work / "runs" / "lstm"
    run_readme(
        "python -m baselines.train --root DATA --model lstm --protocol paper --out runs/lstm",
        {"DATA": root, "runs/lstm": runs},
        cwd=work,
        extra=("--quick", "--history", "8", *TINY_TRAINING, "--no-progress"),
    )
    assert (runs / "best.pt").is_file() and (runs / "last.pt").is_file()
    out = run_readme(
        "python -m baselines.evaluate --checkpoint-dir runs/lstm --root DATA",
        {"DATA": root, "runs/lstm": runs},
        cwd=work,
    )
    for seq in ("D_w", "D_r", "D_c"):
        assert seq in out.stdout
    assert any((runs / "eval").iterdir())


def test_tables_small(work: Path) -> None:
    out = run_readme(
        "python -m baselines.tables --root DATA --out tables/ [--quick]",
        {"DATA": work / "DATA", "tables/": work / "tables"},
        cwd=work,
        extra=("--help",),
    )
    assert "--quick" in out.stdout and "--tables" in out.stdout


def test_demo_runs_small(work: Path) -> None:
    out = run_readme("python -m baselines.demo", {}, cwd=work, extra=("--help",))
    assert "--duration" in out.stdout and "--subjects" in out.stdout


# --------------------------------------------------------------------------- examples


def test_example_quickstart_on_a_root(
    work: Path, prepared_data: tuple[Path, subprocess.CompletedProcess[str]]
) -> None:
    out = _run(
        [
            sys.executable,
            str(REPO / "examples" / "quickstart.py"),
            "--root",
            str(prepared_data[0]),
            "--history",
            "8",
        ],
        cwd=work,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "one epoch:" in out.stdout and "test sample 0: sequence D_" in out.stdout


def test_example_own_recording(work: Path, own_bag: tuple[Path, Path, Path]) -> None:
    simulated = _run(
        [
            sys.executable,
            str(REPO / "examples" / "own_recording.py"),
            "--duration",
            "20",
        ],
        cwd=work,
    )
    assert simulated.returncode == 0, simulated.stderr[-3000:]
    assert "vs simulated truth: R_HI error" in simulated.stdout
    out_h5 = work / "own_example.h5"
    given = _run(
        [
            sys.executable,
            str(REPO / "examples" / "own_recording.py"),
            "--bag",
            str(own_bag[0]),
            "--imu-topic",
            "helmet=/my/imu",
            "--vicon-topic",
            "/vrpn/helmet",
            "--out",
            str(out_h5),
        ],
        cwd=work,
    )
    assert given.returncode == 0, given.stderr[-3000:]
    assert "IMU 'helmet' on /my/imu" in given.stdout and out_h5.is_file()
    missing = _run(
        [sys.executable, str(REPO / "examples" / "own_recording.py"), "--bag", str(own_bag[0])],
        cwd=work,
    )
    assert missing.returncode == 2 and "--imu-topic" in missing.stderr
