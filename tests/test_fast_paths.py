"""The speed paths of issue 16's second pass give what the plain paths give.

Uncompressed ROS1 chunks read in place from a memory map (and the reads when the file cannot
be mapped), the knot derivative of the IMU low-pass taken from the spline's coefficients, the
Vicon pose evaluated with the position and rotation coefficients joined, and the pool's
costliest-first order. References: the messages written (the bag), scipy's ``CubicSpline``
and ``PPoly`` evaluations, the input order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline, PPoly

from helmetposer_data import bag
from helmetposer_data.bag import ros1
from helmetposer_data.groundtruth import calibration, interpolation
from helmetposer_data.prepare import jobs
from tests.support.bags import (
    TS1,
    ImuTruth,
    PoseTruth,
    assert_imu_equals,
    assert_poses_equal,
    write_ros1,
)


@pytest.fixture(scope="module")
def plain_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, ImuTruth, PoseTruth]:
    imu, poses = ImuTruth(900, seed=3), PoseTruth(250, seed=4)
    path = write_ros1(
        tmp_path_factory.mktemp("fast") / "plain.bag",
        [
            ("/imu", "sensor_msgs/msg/Imu", imu.messages(TS1)),
            (
                "/vicon/helmet",
                "geometry_msgs/msg/PoseStamped",
                poses.messages(TS1, "geometry_msgs/msg/PoseStamped"),
            ),
        ],
        chunk_threshold=8_000,  # many chunks
    )
    return path, imu, poses


@pytest.mark.parametrize("mapped", [True, False], ids=["mapped", "read"])
@pytest.mark.parametrize("batch_bytes", [1, 30_000, 32 << 20], ids=["each", "some", "all"])
def test_uncompressed_chunks_decode_to_the_messages_written(
    plain_bag: tuple[Path, ImuTruth, PoseTruth],
    monkeypatch: pytest.MonkeyPatch,
    mapped: bool,
    batch_bytes: int,
) -> None:
    """One chunk per batch, several, all of them; in place from the map or copied."""
    path, imu_truth, pose_truth = plain_bag
    monkeypatch.setattr(ros1, "_BATCH_BYTES", batch_bytes)
    if not mapped:
        monkeypatch.setattr(ros1.Ros1Bag, "_whole", lambda self: None)
    seq = bag.read_sequence(path, {"imu": "/imu"}, "/vicon/helmet")
    assert_imu_equals(seq.imus["imu"], imu_truth)
    assert_poses_equal(seq.vicon, pose_truth)
    for array in (seq.imus["imu"].acc, seq.imus["imu"].t, seq.vicon.p, seq.vicon.q_wxyz):
        assert array.flags.writeable  # decoded copies, not views of the read-only map


def test_a_chunk_cut_short_is_reported_as_truncated(
    plain_bag: tuple[Path, ImuTruth, PoseTruth], tmp_path: Path
) -> None:
    data = plain_bag[0].read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(bag.BagError, match=r"cut\.bag"):
        bag.read_sequence(cut, {"imu": "/imu"}, "/vicon/helmet")


def test_the_knot_derivative_is_scipys_derivative_at_the_knots() -> None:
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.uniform(0.004, 0.006, 500))
    y = np.column_stack([rng.normal(size=500), np.full(500, 2.0), np.linspace(-1, 1, 500)])
    expected = CubicSpline(x, y)(x, 1)  # scipy's class and evaluation: the reference
    got = calibration._derivative_at_knots(interpolation.cubic_spline(x, y))
    assert got.tobytes() == expected.tobytes()  # bit for bit, signs of zeros included
    assert not np.signbit(got[:, 1]).any()  # the constant column: +0.0, as scipy gives


def test_the_joined_pose_spline_evaluates_each_column_as_its_own_spline() -> None:
    rng = np.random.default_rng(8)
    x = np.linspace(0.0, 10.0, 800)
    p, q = rng.normal(size=(800, 3)), rng.normal(size=(800, 4))
    position, rotation = CubicSpline(x, p), CubicSpline(x, q)
    joined = PPoly.construct_fast(np.concatenate([position.c, rotation.c], axis=2), x)
    tq = rng.uniform(-0.5, 10.5, 3000)  # inside, on no knot, and extrapolated
    for nu in (0, 1, 2):
        expected = np.concatenate([position(tq, nu), rotation(tq, nu)], axis=1)
        assert joined(tq, nu).tobytes() == expected.tobytes()


def test_the_fitted_vicon_segments_carry_the_joined_spline() -> None:
    t = np.arange(0.0, 20.0, 0.01)
    p = np.column_stack([np.sin(t), np.cos(0.5 * t), 0.1 * t])
    half = 0.5 * np.sin(0.3 * t)
    q = np.column_stack([np.cos(half), np.sin(half), np.zeros_like(t), np.zeros_like(t)])

    class Poses:
        def __init__(self) -> None:
            self.t, self.p, self.q_wxyz, self.valid = t, p, q, np.ones(t.size, bool)

    spline = interpolation.fit_vicon(Poses(), smoothing=(8.0, 6.0))
    tq = np.linspace(1.0, 19.0, 777)
    track = spline.evaluate(tq)
    for segment in spline._segments:
        np.testing.assert_array_equal(segment.pose.x, segment.position.x)
        np.testing.assert_array_equal(segment.pose.c[..., :3], segment.position.c)
        np.testing.assert_array_equal(segment.pose.c[..., 3:], segment.rotation.c)
    # the position the joined spline gives is the motion (the 8 Hz low-pass of a 0.16 Hz sine
    # passes it to within 1e-3 away from the ends)
    expected = np.column_stack([np.sin(tq), np.cos(0.5 * tq), 0.1 * tq])
    np.testing.assert_allclose(track.p, expected, atol=1e-3)


def _square(x: int) -> int:
    return x * x


def test_the_costliest_items_go_first_and_the_results_keep_the_input_order() -> None:
    items = [3, 9, 1, 7, 7]
    assert jobs._order(items, float) == [1, 3, 4, 0, 2]  # ties keep the input order
    assert jobs._order(items, None) == [0, 1, 2, 3, 4]
    for workers in (1, 2):
        got = jobs.run_parallel(_square, items, workers, progress=False, cost=float)
        assert got == [9, 81, 1, 49, 49]


def test_a_bag_costs_its_size(tmp_path: Path) -> None:
    (tmp_path / "a.bag").write_bytes(b"x" * 10)
    folder = tmp_path / "ros2"
    folder.mkdir()
    (folder / "a.db3").write_bytes(b"x" * 7)
    (folder / "metadata.yaml").write_bytes(b"x" * 3)
    assert jobs.bag_size(tmp_path / "a.bag") == 10
    assert jobs.bag_size(folder) == 10
    assert jobs.bag_size(tmp_path / "missing.bag") == 0
