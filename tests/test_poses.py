"""Pose conventions and trajectory files (rawslam_exp.data.poses)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rawslam_exp.data.poses import (c2w_to_euler, c2w_to_tum, euler_to_c2w, read_rawslam_groundtruth,
                                    read_tum_trajectory, tum_to_c2w, write_rawslam_groundtruth,
                                    write_tum_trajectory)


def _random_poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.uniform(-5, 5, (n, 3))
    return T


def _large_angles() -> np.ndarray:
    """Large Euler angles, including pitch at and next to ±90° (gimbal lock) and ±180° wraps."""
    rng = np.random.default_rng(1)
    a = [rng.uniform([-180, -89, -180], [180, 89, 180], (50, 3))]
    a.append(np.array([[170.0, 89.999, -170.0], [-179.9, -89.99, 179.9], [45.0, 90.0, 30.0], [10.0, -90.0, -60.0],
                       [179.999, 0.0, -179.999], [0.0, 0.0, 0.0], [-120.0, 60.0, 150.0]]))
    return np.vstack(a)


@pytest.mark.filterwarnings("ignore:Gimbal lock detected")  # expected at pitch ±90°
def test_euler_round_trip_large_angles_recovers_the_rotation():
    eul = _large_angles()
    xyz = np.random.default_rng(2).normal(size=(len(eul), 3))
    T = euler_to_c2w(xyz, eul)
    assert T.shape == (len(eul), 4, 4) and T.dtype == np.float64
    np.testing.assert_allclose(T[:, 3], np.tile([0, 0, 0, 1.0], (len(eul), 1)))
    # Orthonormal with det +1.
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.tile(np.eye(3), (len(eul), 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    xyz2, eul2 = c2w_to_euler(T)
    np.testing.assert_allclose(xyz2, xyz, atol=1e-12)
    # Euler angles are not unique (gimbal lock, ±180° wraps): compare the rotations they produce.
    R2 = euler_to_c2w(xyz2, eul2)[:, :3, :3]
    np.testing.assert_allclose(R2, R, atol=1e-9)


def test_euler_round_trip_angles_away_from_gimbal_lock_are_recovered_exactly():
    eul = np.random.default_rng(3).uniform([-179, -85, -179], [179, 85, 179], (200, 3))
    _, eul2 = c2w_to_euler(euler_to_c2w(np.zeros((200, 3)), eul))
    np.testing.assert_allclose(eul2, eul, atol=1e-9)


def test_euler_convention_is_extrinsic_xyz():
    # Extrinsic x, y, z: R = Rz · Ry · Rx.
    ax, ay, az = 30.0, -50.0, 120.0
    T = euler_to_c2w([0, 0, 0], [ax, ay, az])[0]
    Rx = Rotation.from_euler("x", ax, degrees=True).as_matrix()
    Ry = Rotation.from_euler("y", ay, degrees=True).as_matrix()
    Rz = Rotation.from_euler("z", az, degrees=True).as_matrix()
    np.testing.assert_allclose(T[:3, :3], Rz @ Ry @ Rx, atol=1e-12)


def test_pose_to_euler_to_pose_random_rotations():
    T = _random_poses(300)
    xyz, eul = c2w_to_euler(T)
    np.testing.assert_allclose(euler_to_c2w(xyz, eul), T, atol=1e-9)


def test_tum_quaternion_round_trip_and_qw_last():
    T = _random_poses(100, seed=4)
    rows = c2w_to_tum(T)
    assert rows.shape == (100, 7)
    np.testing.assert_allclose(tum_to_c2w(rows), T, atol=1e-12)
    # qw last: the identity rotation is (0, 0, 0, 1).
    np.testing.assert_allclose(c2w_to_tum(np.eye(4))[0, 3:], [0, 0, 0, 1.0])


def test_rawslam_groundtruth_file_round_trip(tmp_path):
    T = _random_poses(20, seed=5)
    ts = np.arange(20) * 0.0333 + 12.5
    p = tmp_path / "groundtruth.txt"
    write_rawslam_groundtruth(p, list(range(20)), ts, T)
    ids, ts2, T2 = read_rawslam_groundtruth(p)
    assert ids == [f"{i:06d}" for i in range(20)]
    np.testing.assert_allclose(ts2, ts, atol=1e-6)
    np.testing.assert_allclose(T2, T, atol=1e-7)


def test_tum_trajectory_file_round_trip(tmp_path):
    T = _random_poses(20, seed=6)
    ts = 1305031229.4331 + np.arange(20) * 0.01
    p = tmp_path / "traj.txt"
    write_tum_trajectory(p, ts, T)
    ts2, T2 = read_tum_trajectory(p)
    np.testing.assert_allclose(ts2, ts, atol=1e-6)
    np.testing.assert_allclose(T2, T, atol=1e-7)


def test_rawslam_groundtruth_comments_blank_lines_and_commas(tmp_path):
    p = tmp_path / "groundtruth.txt"
    p.write_text("# frame_id timestamp_ms x y z rot_x rot_y rot_z\n\n3, 100.0, 1, 2, 3, 0, 0, 90\n")
    ids, ts, T = read_rawslam_groundtruth(p)
    assert ids == ["000003"] and ts[0] == pytest.approx(0.1)
    np.testing.assert_allclose(T[0, :3, 3], [1, 2, 3])
    np.testing.assert_allclose(T[0, :3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize("row, what", [("0 0.0 1 2 3 4 5", "expected 8 columns"),
                                       ("0 0.0 1 2 x 4 5 6", "non-numeric")])
def test_rawslam_groundtruth_malformed_row_names_file_and_line(tmp_path, row, what):
    p = tmp_path / "groundtruth.txt"
    p.write_text("# header\n0 0.0 0 0 0 0 0 0\n" + row + "\n")
    with pytest.raises(ValueError, match=what) as exc:
        read_rawslam_groundtruth(p)
    assert f"{p}:3" in str(exc.value)


def test_tum_trajectory_malformed_row_names_file_and_line(tmp_path):
    p = tmp_path / "traj.txt"
    p.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n")
    with pytest.raises(ValueError, match="expected 8 columns") as exc:
        read_tum_trajectory(p)
    assert f"{p}:2" in str(exc.value)


@pytest.mark.parametrize("reader", [read_rawslam_groundtruth, read_tum_trajectory])
@pytest.mark.parametrize("text", ["", "# only a comment\n\n"])
def test_empty_trajectory_file_is_an_error_naming_the_file(tmp_path, reader, text):
    p = tmp_path / "empty.txt"
    p.write_text(text)
    with pytest.raises(ValueError, match="no poses") as exc:
        reader(p)
    assert str(p) in str(exc.value)


def test_missing_groundtruth_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="groundtruth.txt"):
        read_rawslam_groundtruth(tmp_path / "groundtruth.txt")


def test_nearest_timestamps_any_order_ties_and_empty():
    from rawslam_exp.data.poses import nearest_timestamps

    ref = np.array([3.0, 1.0, 2.0])
    idx, dist = nearest_timestamps(np.array([0.9, 1.5, 2.6, 9.0]), ref)
    assert idx.tolist() == [1, 1, 0, 0]  # 1.5 is a tie between 1.0 and 2.0: the earlier
    assert np.allclose(dist, [0.1, 0.5, 0.4, 6.0])
    idx, dist = nearest_timestamps(np.array([5.0]), np.array([4.0]))
    assert idx.tolist() == [0] and dist.tolist() == [1.0]
    idx, dist = nearest_timestamps(np.array([1.0]), np.array([]))
    assert idx.tolist() == [-1] and np.isinf(dist).all()


def test_align_positions_se3_recovers_a_rigid_motion():
    from scipy.spatial.transform import Rotation

    from rawslam_exp.data.poses import align_positions_se3

    gt = np.random.default_rng(0).normal(size=(10, 3))
    R = Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix()
    est = gt @ R.T + np.array([1.0, -2.0, 0.5])
    assert np.allclose(align_positions_se3(est, gt), gt, atol=1e-9)
    line = np.outer(np.arange(4.0), [1.0, 0.0, 0.0])  # collinear: undefined, returned as is
    assert np.array_equal(align_positions_se3(line, line + 1.0), line)
