"""Split presets: disjoint train vs val/test, complete where the protocol covers everything."""

from __future__ import annotations

import pytest

from helmetposer_data import registry, splits

ALL = set(registry.SEQUENCES)


@pytest.mark.parametrize("name", splits.available_protocols())
def test_every_preset_has_disjoint_train_and_eval_splits(name: str) -> None:
    p = splits.get_protocol(name)
    assert p.train and p.test and p.val
    assert not set(p.train) & set(p.test)
    assert not set(p.train) & set(p.val)
    assert set(p.all_sequences) <= ALL


def test_paper_protocol_holds_out_subject_d() -> None:
    p = splits.get_protocol("paper")
    assert p.test == p.val == ("D_w", "D_r", "D_c")
    assert set(p.train) | set(p.test) == ALL
    assert all(not s.startswith("D_") for s in p.train)
    assert {p.train_imu, p.val_imu, p.test_imu} == {"livox"}
    assert splits.get_protocol(None) == p


def test_loso_folds_are_complete_and_test_each_sequence_once() -> None:
    folds = splits.loso_folds()
    assert len(folds) == 10
    tested = [s for fold in folds for s in fold.test]
    assert sorted(tested) == sorted(ALL)
    for fold in folds:
        assert set(fold.train) | set(fold.test) == ALL
        subject = fold.name.split(":")[1]
        assert {s.split("_")[0] for s in fold.test} == {subject}


def test_cross_motion_trains_on_one_motion_and_tests_on_the_others() -> None:
    covered: set[str] = set()
    for motion in "wrc":
        p = splits.get_protocol(f"cross_motion:{motion}")
        assert {s.split("_")[1] for s in p.train} == {motion}
        assert motion not in {s.split("_")[1] for s in p.test}
        assert {s.split("_")[0] for s in p.test} == {"D"}
        assert "D" not in {s.split("_")[0] for s in p.train}
        covered |= set(p.train) | set(p.test)
    assert covered == ALL
    everyone = splits.get_protocol("cross_motion:walk:all")
    assert set(everyone.train) | set(everyone.test) == ALL
    assert len(everyone.train) == 10 and len(everyone.test) == 20


def test_cross_imu_trains_on_livox_and_tests_on_vectornav() -> None:
    p = splits.get_protocol("cross_imu")
    assert (p.train_imu, p.val_imu, p.test_imu) == ("livox", "vectornav", "vectornav")
    assert p.imu_for("test") == "vectornav"
    assert p.train == splits.paper().train
    back = splits.get_protocol("cross_imu:vectornav")
    assert (back.train_imu, back.test_imu) == ("vectornav", "livox")


def test_plain_lists_mappings_and_strings() -> None:
    a = splits.Protocol.from_lists("a_w, B-r", test=["D_w"])
    assert a.train == ("A_w", "B_r") and a.val == ("D_w",)
    b = splits.get_protocol({"train": ["A_w", "B_r"], "test": ["D_w"], "val": ["D_w"]})
    assert (b.train, b.val, b.test) == (a.train, a.val, a.test)
    c = splits.get_protocol("train=A_w,B_r;test=D_w;imu=vectornav")
    assert c.train == a.train and c.test_imu == "vectornav"
    assert splits.Protocol.from_dict(c.to_dict()) == c


def test_errors_name_the_problem() -> None:
    with pytest.raises(splits.SplitError, match="presets are"):
        splits.get_protocol("nope")
    with pytest.raises(splits.SplitError, match="both 'train' and"):
        splits.Protocol.from_lists(["A_w"], test=["A_w"])
    with pytest.raises(splits.SplitError, match="subjects are A-J"):
        splits.get_protocol("loso:Z")
    with pytest.raises(splits.SplitError, match="motions are"):
        splits.get_protocol("cross_motion:swim")
    with pytest.raises(splits.SplitError, match="'train', 'val' and 'test'"):
        splits.paper().sequences("dev")
    with pytest.raises(splits.SplitError, match="no IMU"):
        splits.Protocol.from_lists(["A_w"], test=["D_w"], imu="xsens")
