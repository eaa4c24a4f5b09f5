import pytest

from helmetposer_data import registry
from helmetposer_data.registry import RegistryError


def test_thirty_sequences_in_subject_then_motion_order():
    ids = list(registry.SEQUENCES)
    assert len(ids) == 30
    assert ids[:3] == ["A_w", "A_r", "A_c"]
    assert ids[-1] == "J_c"


def test_table1_metadata():
    e = registry.SUBJECTS["E"]
    assert (e.height_m, e.weight_kg, e.gender) == (2.08, 85, "male")
    assert [s.id for s in registry.SUBJECTS.values() if s.gender == "female"] == list("FGHIJ")


def test_imus_and_vicon_match_table2():
    assert registry.IMUS["livox"].topic == "/livox/imu"
    assert registry.IMUS["livox"].acc_unit_recorded == "g"
    assert registry.IMUS["vectornav"].topic == "/vectorNAV/IMU"
    assert all(i.rate_hz == 200.0 for i in registry.IMUS.values())
    assert registry.VICON.topic == "/vicon/helmet"
    assert registry.VICON.rate_hz == 50.0


@pytest.mark.parametrize("text", ["A_w", "a_w", "A-w", "Aw", "A_walk", "a_w.bag", " A_W "])
def test_parse_sequence_tolerant(text):
    assert registry.parse_sequence(text).id == "A_w"


def test_parse_sequence_names_the_problem():
    with pytest.raises(RegistryError, match="no subject 'K'; subjects are A-J"):
        registry.parse_sequence("K_w")
    with pytest.raises(RegistryError, match="motions are 'w'"):
        registry.parse_sequence("A_x")
    with pytest.raises(RegistryError, match="not a sequence id"):
        registry.parse_sequence("_")


def test_parse_imu_lists_choices():
    assert registry.parse_imu("VN-100").name == "vectornav"
    assert registry.parse_imu("/vectorNAV/IMU").name == "vectornav"
    with pytest.raises(RegistryError, match=r"'livox'.*'vectornav'"):
        registry.parse_imu("xsens")


def test_select_sequences_combines_filters():
    assert [s.id for s in registry.select_sequences(subjects="D")] == ["D_w", "D_r", "D_c"]
    assert [s.id for s in registry.select_sequences(subjects=["A", "B"], motions="run")] == [
        "A_r",
        "B_r",
    ]
    assert [s.id for s in registry.select_sequences(sequences="b_c,A_w")] == ["A_w", "B_c"]
    assert [s.id for s in registry.select_sequences(sequences=["b_c,A_w"])] == ["A_w", "B_c"]
    assert len(registry.select_sequences()) == 30
    with pytest.raises(RegistryError, match="no sequence matches"):
        registry.select_sequences(subjects="A", sequences="B_w")


def test_sequence_filename():
    assert registry.parse_sequence("J_c").filename == "J_c.bag"
