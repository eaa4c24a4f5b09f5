"""prepare: the orchestrator, settings slots (keyed files, --list, --remove), the CLI."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helmetposer_data import prepare
from helmetposer_data.cache import open_sequence
from helmetposer_data.config import GroundTruthConfig
from helmetposer_data.dataset import HelmetPoserDataset
from helmetposer_data.layout import DatasetRoot
from helmetposer_data.prepare import PrepareError, ensure_prepared, prepare_root
from tests.support.fixtures import build_root, prepared, raw

REPO = Path(__file__).resolve().parents[1]
LONG_WINDOWS = GroundTruthConfig(window_intervals=200)


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Root with raw/{A_w,B_r,D_w}.bag and the default slot (read-only use)."""
    return build_root(tmp_path_factory.getbasetemp())


def _root_with(synthetic_root: Path, dest: Path, *seqs: str, prepare_default: bool) -> Path:
    """A root holding the raw bags ``seqs`` (and their default-slot files when asked)."""
    for seq in seqs:
        raw(dest, seq).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(raw(synthetic_root, seq), raw(dest, seq))
        if prepare_default:
            DatasetRoot(dest).ensure_slot(GroundTruthConfig())
            shutil.copy2(prepared(synthetic_root, seq), prepared(dest, seq))
    return dest


def _leftovers(root: Path) -> list[str]:
    """Lock files and temporary files anywhere under ``root``."""
    return sorted(
        str(p.relative_to(root))
        for p in root.rglob("*")
        if p.name.endswith((".lock", ".tmp")) or p.name == ".locks"
    )


# --------------------------------------------------------------------------- slots


def test_other_settings_never_touch_the_first_file(synthetic_root: Path, tmp_path: Path) -> None:
    root = _root_with(synthetic_root, tmp_path / "root", "D_w", prepare_default=False)
    [result] = prepare_root(root, "D_w", settings=LONG_WINDOWS, progress=False)
    assert result.error is None and result.path == prepared(root, "D_w", LONG_WINDOWS)
    first = result.path.read_bytes()
    assert open_sequence(result.path).settings.window_intervals == 200

    ds = HelmetPoserDataset(root, sequences="D_w", sample="preintegration", download=True)

    assert result.path.read_bytes() == first  # still there, byte-identical
    default_file = prepared(root, "D_w")
    assert default_file != result.path and default_file.is_file()
    assert ds.sequence("D_w").imu("livox").config.window_intervals == 100
    windows = ds.sequence("D_w").imu("livox").windows
    assert (windows.stop - windows.start == 100).all()
    # and the other way round: the long-window dataset reads its own slot, untouched
    default_bytes = default_file.read_bytes()
    long = HelmetPoserDataset(
        root, sequences="D_w", sample="preintegration", groundtruth=LONG_WINDOWS
    )
    assert long.sequence("D_w").imu("livox").config.window_intervals == 200
    assert result.path.read_bytes() == first and default_file.read_bytes() == default_bytes
    assert _leftovers(root) == []


def test_list_and_remove_slots(synthetic_root: Path, tmp_path: Path, capsys) -> None:
    root = _root_with(synthetic_root, tmp_path / "root", "D_w", prepare_default=True)
    assert prepare.main(["--root", str(root), "--window-intervals", "200", "--quiet"]) == 0
    capsys.readouterr()
    legacy = DatasetRoot(root).prepared_dir / "A_w.h5"
    shutil.copy2(prepared(synthetic_root, "A_w"), legacy)  # a file of the layout before slots

    assert prepare.main(["--root", str(root), "--list"]) == 0
    listing = capsys.readouterr().out
    long_fp, default_fp = LONG_WINDOWS.fingerprint(), GroundTruthConfig().fingerprint()
    assert f"{long_fp}  current; 1 sequences (D_w)" in listing
    assert "settings: window_intervals=200" in listing
    assert f"{default_fp}  current" in listing and "settings: defaults" in listing
    assert "legacy (layout before slots, not used): 1 files (A_w)" in listing

    statuses = {s.fingerprint: s for s in prepare.slot_statuses(root)}
    assert statuses[long_fp].current and statuses[long_fp].sequences == ("D_w",)
    assert statuses[long_fp].size_bytes == prepared(root, "D_w", LONG_WINDOWS).stat().st_size

    assert prepare.main(["--root", str(root), "--remove", long_fp]) == 0
    assert f"removed slot {long_fp}" in capsys.readouterr().out
    assert not DatasetRoot(root).slot_dir(LONG_WINDOWS).exists()
    assert prepared(root, "D_w").is_file()  # the other slot is untouched
    assert prepare.main(["--root", str(root), "--remove", long_fp]) == 1
    assert f"no prepared slot {long_fp!r}" in capsys.readouterr().err
    assert prepare.main(["--root", str(root), "--remove", "legacy"]) == 0
    assert not legacy.exists() and "removed 1 legacy" in capsys.readouterr().out


def test_an_outdated_slot_file_is_listed_and_rebuilt_in_place(
    synthetic_root: Path, tmp_path: Path
) -> None:
    import h5py

    root = _root_with(synthetic_root, tmp_path / "root", "D_w", prepare_default=True)
    with h5py.File(prepared(root, "D_w"), "r+") as h5:
        h5.attrs["package_version"] = "0.0.1"
        old_build = h5.attrs["build_id"]
    [status] = prepare.slot_statuses(root)
    assert not status.current and "1 of 1 files need a rebuild (D_w)" in str(status.outdated)
    paths = ensure_prepared(root, ["D_w"])
    assert paths == {"D_w": prepared(root, "D_w")}
    assert open_sequence(paths["D_w"]).attrs["build_id"] != old_build
    assert prepare.slot_statuses(root)[0].current


def test_settings_file_selects_the_slot(synthetic_root: Path, tmp_path: Path, capsys) -> None:
    root = _root_with(synthetic_root, tmp_path / "root", "D_w", prepare_default=False)
    slot = DatasetRoot(root).ensure_slot(LONG_WINDOWS)
    assert prepare.main(["--root", str(root), "--settings", str(slot / "settings.json"), "-q"]) == 0
    assert prepared(root, "D_w", LONG_WINDOWS).is_file()
    assert not DatasetRoot(root).slot_dir(GroundTruthConfig()).exists()
    bad = tmp_path / "bad.json"
    bad.write_text('{"window_lenght": 3}')
    assert prepare.main(["--root", str(root), "--settings", str(bad)]) == 2
    assert "unknown GroundTruthConfig keys ['window_lenght']" in capsys.readouterr().err


def test_parallel_preparation_leaves_no_lock_or_temp_file(
    synthetic_root: Path, tmp_path: Path
) -> None:
    root = _root_with(synthetic_root, tmp_path / "root", "A_w", "D_w", prepare_default=False)
    results = prepare_root(root, workers=2, progress=False)
    assert [r.sequence_id for r in results] == ["A_w", "D_w"]
    assert all(r.error is None and r.summary["livox"].windows > 0 for r in results)
    assert _leftovers(root) == []
    slot = DatasetRoot(root).slot_dir(GroundTruthConfig())
    assert sorted(p.name for p in slot.iterdir()) == ["A_w.h5", "D_w.h5", "settings.json", "survey"]
    assert sorted(p.name for p in (slot / "survey").iterdir()) == [
        "A_w.survey.json",
        "D_w.survey.json",
    ]


def test_ensure_prepared_names_other_slots_when_a_sequence_is_missing(
    synthetic_root: Path, tmp_path: Path
) -> None:
    root = tmp_path / "root"
    DatasetRoot(root).ensure_slot(LONG_WINDOWS)
    shutil.copy2(prepared(synthetic_root, "D_w"), prepared(root, "D_w", LONG_WINDOWS))
    with pytest.raises(PrepareError) as info:
        ensure_prepared(root, ["D_w"])
    message = str(info.value)
    assert "no up-to-date prepared file in" in message and "download=True" in message
    assert "with other settings (window_intervals=200)" in message
    assert f"--root {root} --sequences D_w" in message


# --------------------------------------------------------------------------- CLI


def test_prepare_cli_root_and_bag(synthetic_root: Path, tmp_path: Path, capsys) -> None:
    root = _root_with(synthetic_root, tmp_path / "root", "D_w", prepare_default=True)
    shutil.copy2(prepared(synthetic_root, "D_w"), tmp_path / "D_w.h5")
    assert prepare.main(["--root", str(root), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "D_w  livox:" in printed and "vectornav:" in printed and "invalid" in printed
    assert "prepared 1/1 sequences" in printed
    assert prepare.main(["--root", str(root), "--sequences", "A_w", "--quiet"]) == 1
    assert "python -m helmetposer_data.download --root" in capsys.readouterr().err
    assert prepare.main(["--root", str(root), "--sequences", "D_w,A_w", "--quiet"]) == 1
    assert "no raw bag for A_w under" in capsys.readouterr().err
    assert prepare.main(["--root", str(root / "raw"), "--quiet"]) == 1
    assert f"give the folder above raw/, {root}" in capsys.readouterr().err
    code = prepare.main(
        [
            "--bag",
            str(raw(synthetic_root, "D_w")),
            "--out",
            str(tmp_path / "D_w.h5"),
            "--imu-topic",
            "livox=/livox/imu",
        ]
    )
    assert code == 0 and open_sequence(tmp_path / "D_w.h5").imus.keys() == {"livox"}
    assert "rate angle RMS" in capsys.readouterr().out
    assert prepare.main(["--root", str(root), "--sequences", "K_w", "--quiet"]) == 2
    assert "subjects are A-J" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        prepare.main(["--bag", "x.bag"])
    with pytest.raises(SystemExit):
        prepare.main(["--list"])  # --list goes with --root


def test_python_dash_m_prepare_lists_slots(synthetic_root: Path) -> None:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-m", "helmetposer_data.prepare", "--root", str(synthetic_root), "--list"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"{GroundTruthConfig().fingerprint()}  current; 3 sequences (A_w,B_r,D_w)" in proc.stdout


def test_the_gravity_of_a_users_own_bag_is_stated(
    synthetic_root: Path, tmp_path: Path, capsys
) -> None:
    """A bag that is not a HelmetPoser recording gets 9.781 only with a note saying so."""
    mine = tmp_path / "mine.bag"  # not a registry id: the user's own recording
    shutil.copy2(raw(synthetic_root, "D_w"), mine)
    out = tmp_path / "mine.h5"
    assert prepare.main(["--bag", str(mine), "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "gravity 9.7810 m/s^2" in text  # every IMU line says which gravity was used
    assert "note: gravity 9.781 m/s^2 used for mine: the HelmetPoser lab's default" in text
    assert "--gravity G" in text and "GroundTruthConfig(gravity=G)" in text
    attrs = open_sequence(out).attrs
    assert attrs["gravity"] == 9.781 and attrs["gravity_source"] == "default (HelmetPoser lab)"
    named = tmp_path / "named.h5"
    args = ["--bag", str(mine), "--out", str(named), "--gravity", "9.81", "--quiet"]
    assert prepare.main(args) == 0
    text = capsys.readouterr().out
    assert "gravity 9.8100 m/s^2" in text and "lab's default" not in text
    attrs = open_sequence(named).attrs
    assert attrs["gravity"] == 9.81 and attrs["gravity_source"] == "settings"
    # the library call warns (a HelmetPoser recording does not)
    from helmetposer_data.cache import GravityWarning, convert_bag

    with pytest.warns(GravityWarning, match="the HelmetPoser lab's default"):
        convert_bag(mine, tmp_path / "api.h5")
