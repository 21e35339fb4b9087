"""RoboNet files (written here in RoboNet's layout) read back, mapped and converted into rac shards."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from rac_core.camera import Camera
from rac_core.cli import app
from rac_core.data import SequenceDataset, dataset_info, read_episode, read_shard_info
from rac_core.data.robonet import (
    RobonetFormatError,
    convert_robonet,
    find_robonet_files,
    read_robonet_trajectory,
)

T, H, W = 6, 64, 80  # frames and stored frame size (multiples of 16, as mp4 encoders like)
LOW = np.array([0.43, -0.34, 0.176, 1.5707963267948966, -1.0])
HIGH = np.array([0.89, 0.32, 0.292, 4.625122517784973, 1.0])


@dataclass
class Written:
    """What a RoboNet file was written with: RGB frames [ncam, T, H, W, 3], states, actions, qpos."""

    path: Path
    frames: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    qpos: np.ndarray


def scene(camera: int, seed: int) -> np.ndarray:
    """uint8 [T, H, W, 3] RGB: smooth gradients and a moving block, distinct per camera (a lossy codec keeps them)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    frames = np.empty((T, H, W, 3), np.uint8)
    for t in range(T):
        image = np.stack([60 + 120 * xx / W, 50 + 40 * camera + 100 * yy / H, 200 - 80 * xx / W], -1)
        x0, y0 = 8 + 6 * t + 3 * seed, 10 + 2 * t + 8 * camera
        image[y0 : y0 + 16, x0 : x0 + 16] = (230, 40 + 60 * camera, 30)
        frames[t] = image.astype(np.uint8)
    return frames


def mp4_bytes(frames: np.ndarray, tmp: Path) -> np.ndarray:
    """An mp4 of RGB ``frames`` as uint8 [bytes], as RoboNet stores it. RoboNet's writer (imageio, libx264)
    encoded H.264; this OpenCV build encodes MPEG-4 part 2 ('mp4v') only, which the reader decodes the same way."""
    path = tmp / "encode.mp4"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (frames.shape[2], frames.shape[1]))
    assert writer.isOpened()
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))  # OpenCV takes BGR: the video then shows the RGB frames
    writer.release()
    data = np.frombuffer(path.read_bytes(), dtype=np.uint8)
    path.unlink()
    return data


def write_robonet(
    path: Path,
    *,
    robot: str = "sawyer",
    seed: int = 0,
    encoding: str = "mp4",
    adim: int = 5,
    primitives: str = "none",
    ncam: int = 2,
    bounds_in_metadata: bool = False,
    low: np.ndarray = LOW,
    high: np.ndarray = HIGH,
) -> Written:
    """A RoboNet trajectory file in RoboNet's layout (file_version 0.1.0)."""
    rng = np.random.default_rng(seed)
    frames = np.stack([scene(c, seed) for c in range(ncam)])
    states = np.zeros((T, 5))
    states[:, :3] = rng.uniform(0.1, 0.9, (T, 3))
    states[:, 3] = rng.uniform(2.0, 4.0, T)
    states[:, 4] = np.where(np.arange(T) % 2 == 0, -1.0, 1.0)  # gripper in [low, high] = [-1, 1]
    actions = np.zeros((T - 1, adim))
    actions[:, :4] = rng.normal(0.0, 0.03, (T - 1, 4))
    if adim == 5:
        actions[:, 4] = np.where(np.arange(T - 1) % 3 == 0, 1.0, -1.0)
    qpos = rng.normal(0.0, 1.0, (T, 7))
    with h5py.File(path, "w") as f:
        f.create_dataset("file_version", data="0.1.0")
        env = f.create_group("env")
        env.attrs["n_cams"] = ncam
        env.attrs["cam_encoding"] = encoding
        for c in range(ncam):
            cam = env.create_group(f"cam{c}_video")
            if encoding == "mp4":
                data = cam.create_dataset("frames", data=mp4_bytes(frames[c], path.parent))
                data.attrs["shape"] = frames[c, 0].shape
                data.attrs["T"] = T
                data.attrs["image_format"] = "RGB"
            else:
                for t in range(T):
                    data = cam.create_dataset(f"frame{t}", data=cv2.imencode(".jpg", frames[c, t][..., ::-1])[1])
                    data.attrs["shape"] = frames[c, t].shape
                    data.attrs["image_format"] = "RGB"
        env.create_dataset("state", data=states)
        env.create_dataset("qpos", data=qpos)
        env.create_dataset("qvel", data=np.zeros((T, 7)))
        env.create_dataset("finger_sensors", data=np.zeros((T, 1)))
        if not bounds_in_metadata:
            env.create_dataset("low_bound", data=np.tile(low, (T, 1)))
            env.create_dataset("high_bound", data=np.tile(high, (T, 1)))
        f.create_group("misc").create_dataset("term_t", data=T - 1)
        f.create_group("policy").create_dataset("actions", data=actions)
        meta = f.create_group("metadata")
        fields = {
            "camera_configuration": "vestri_table3", "camera_type": "Logitech C920", "policy_desc": "random policy",
            "bin_type": "wooden_bin", "bin_insert": "none", "robot": robot, "gripper": "default", "background": "lab",
            "primitives": primitives, "action_space": "x,y,z,theta" if adim == 4 else "x,y,z,theta,gripper",
            "contains_annotation": False,
        }
        for key, value in fields.items():
            meta.attrs[key] = value
        meta.attrs["object_classes"] = ["toys", "cloth"]
        if bounds_in_metadata:
            meta.attrs["low_bound"], meta.attrs["high_bound"] = low, high
    return Written(path, frames, states, actions, qpos)


def mean_abs_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.float64) - b.astype(np.float64)).mean())


# ---------------------------------------------------------------------------------------------- reading


@pytest.mark.parametrize("encoding", ["mp4", "jpeg"])
def test_trajectory_reads_back_with_shapes_pixels_and_metadata(tmp_path: Path, encoding: str) -> None:
    written = write_robonet(tmp_path / "berkeley_sawyer_traj0.hdf5", encoding=encoding)
    for camera in (0, 1):
        native = read_robonet_trajectory(written.path, camera=camera, image_size=None)
        assert native.images.shape == (T, H, W, 3) and native.images.dtype == np.uint8
        assert mean_abs_error(native.images, written.frames[camera]) < 8  # lossy codec: < 8 / 255 on average
        other = written.frames[1 - camera]
        assert mean_abs_error(native.images, other) > 2 * mean_abs_error(native.images, written.frames[camera])

    small = read_robonet_trajectory(written.path, camera=1, image_size=(40, 32))
    assert small.images.shape == (T, 32, 40, 3) and small.image_size == (40, 32) and small.frame_size == (W, H)
    expected = np.stack([cv2.resize(f, (40, 32), interpolation=cv2.INTER_AREA) for f in written.frames[1]])
    assert mean_abs_error(small.images, expected) < 8
    assert small.actions.shape == (T - 1, 5) and small.actions.dtype == np.float32
    assert small.states.shape == (T, 5) and small.states.dtype == np.float32
    np.testing.assert_allclose(small.states, written.states, rtol=1e-6)
    np.testing.assert_allclose(small.actions, written.actions, rtol=1e-6)
    np.testing.assert_allclose(small.qpos, written.qpos, rtol=1e-6)
    np.testing.assert_allclose(small.low_bound, LOW)
    np.testing.assert_allclose(small.high_bound, HIGH)
    assert small.robot == "sawyer" and small.length == T
    meta = small.metadata
    assert meta["camera_configuration"] == "vestri_table3" and meta["object_classes"] == ["toys", "cloth"]
    assert meta["contains_annotation"] is False and meta["file_version"] == "0.1.0"
    assert (meta["ncam"], meta["img_encoding"], meta["image_format"], meta["frame_dim"]) == (2, encoding, "RGB", [H, W])
    assert (meta["img_T"], meta["state_T"], meta["action_T"], meta["sdim"], meta["adim"]) == (T, T, T - 1, 5, 5)


def test_bgr_image_format_and_bounds_in_metadata(tmp_path: Path) -> None:
    written = write_robonet(tmp_path / "traj.hdf5", bounds_in_metadata=True)
    with h5py.File(written.path, "r+") as f:  # the same pixels, declared as stored in BGR order
        f["env/cam0_video/frames"].attrs["image_format"] = "BGR"
    trajectory = read_robonet_trajectory(written.path, image_size=None)
    assert mean_abs_error(trajectory.images, written.frames[0][..., ::-1]) < 8
    np.testing.assert_allclose(trajectory.high_bound, HIGH)


# ---------------------------------------------------------------------------------------------- errors


def _broken(tmp_path: Path, change) -> Path:
    path = write_robonet(tmp_path / "broken_traj.hdf5").path
    with h5py.File(path, "r+") as f:
        change(f)
    return path


def _replace_video(f: h5py.File, data: np.ndarray, T_attr: int = T) -> None:
    old = f["env/cam0_video/frames"]
    attrs = dict(old.attrs)
    del f["env/cam0_video/frames"]
    new = f["env/cam0_video"].create_dataset("frames", data=data)
    new.attrs.update(attrs)
    new.attrs["T"] = T_attr


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: f.__delitem__("policy"), "missing /policy/actions"),
        (lambda f: f.__delitem__("metadata"), "missing /metadata"),
        (lambda f: f["env/cam0_video"].__delitem__("frames"), "missing /env/cam0_video/frames"),
        (lambda f: f["env/cam0_video/frames"].attrs.__delitem__("T"), "/env/cam0_video/frames has no attribute 'T'"),
        (lambda f: f["env"].attrs.__setitem__("cam_encoding", "gif"), "cam_encoding' is 'gif'"),
        (lambda f: _replace_video(f, f["env/cam0_video/frames"][()][: f["env/cam0_video/frames"].shape[0] // 2]), "cannot decode"),
        (lambda f: _replace_video(f, f["env/cam0_video/frames"][()], T_attr=T + 3), f"decodes to {T} frame(s), but its attribute T says {T + 3}"),
        (lambda f: f["env/cam0_video/frames"].attrs.__setitem__("shape", (H, W // 2, 3)), "but attribute 'shape' says"),
        (lambda f: (f["policy"].__delitem__("actions"), f["policy"].create_dataset("actions", data=np.zeros((T, 5)))), "mismatched lengths"),
        (lambda f: (f["env"].__delitem__("state"), f["env"].create_dataset("state", data=np.zeros((T + 1, 5)))), "mismatched lengths"),
        (lambda f: f["env/state"].__setitem__((2, 1), np.nan), "/env/state contains NaN or infinite values (first in row 2)"),
        (lambda f: f["env/high_bound"].__setitem__((3, 0), 5.0), "/env/high_bound changes during the trajectory"),
        (lambda f: (f["env"].__delitem__("low_bound"),), "no low_bound"),
        (lambda f: f["metadata"].attrs.__setitem__("robot", ""), "attribute 'robot' must be a non-empty string"),
    ],
    ids=["no-policy", "no-metadata", "no-video", "no-T", "encoding", "truncated-video", "short-video", "frame-size",
         "actions-length", "states-length", "nan-state", "moving-bounds", "no-bounds", "no-robot"],
)
def test_bad_files_fail_naming_file_and_field(tmp_path: Path, change, message: str) -> None:
    path = _broken(tmp_path, change)
    with pytest.raises(RobonetFormatError) as error:
        read_robonet_trajectory(path)
    assert str(path) in str(error.value) and message in str(error.value)


def test_non_hdf5_missing_file_and_camera_out_of_range(tmp_path: Path) -> None:
    text = tmp_path / "notes.hdf5"
    text.write_text("not an HDF5 file")
    with pytest.raises(RobonetFormatError, match="notes.hdf5: not an HDF5 file"):
        read_robonet_trajectory(text)
    truncated = write_robonet(tmp_path / "cut.hdf5").path
    truncated.write_bytes(truncated.read_bytes()[:2000])
    with pytest.raises(RobonetFormatError, match="cut.hdf5"):
        read_robonet_trajectory(truncated)
    with pytest.raises(FileNotFoundError):
        read_robonet_trajectory(tmp_path / "absent.hdf5")
    path = write_robonet(tmp_path / "ok.hdf5", ncam=1).path
    with pytest.raises(RobonetFormatError, match=r"ok.hdf5: camera 1 out of range; the file has n_cams=1"):
        read_robonet_trajectory(path, camera=1)


def test_mapping_refuses_what_it_cannot_map(tmp_path: Path) -> None:
    four = write_robonet(tmp_path / "four.hdf5", adim=4, primitives="none").path
    with pytest.raises(RobonetFormatError, match=r"four.hdf5: /policy/actions has 4 columns with primitives 'none'"):
        convert_robonet(four, tmp_path / "out", progress=False)
    raw = _broken(tmp_path, lambda f: f["env/state"].__setitem__((0, 0), 0.6 / 0.02))  # looks like raw centimetres
    with pytest.raises(RobonetFormatError, match="broken_traj.hdf5: /env/state x, y, z span"):
        convert_robonet(raw, tmp_path / "out", progress=False)
    assert not list((tmp_path / "out").glob("*.h5"))


# ---------------------------------------------------------------------------------------------- conversion


def test_conversion_maps_states_and_actions_and_reads_as_dataset(tmp_path: Path) -> None:
    src = tmp_path / "robonet"
    src.mkdir()
    sawyer = [write_robonet(src / f"berkeley_sawyer_traj{i}.hdf5", seed=i) for i in range(3)]
    autograsp = write_robonet(src / "penn_baxter_left_traj0.hdf5", robot="baxter", adim=4, primitives="autograsp", seed=5)
    out = tmp_path / "shards"

    result = convert_robonet(src, out, camera=1, image_size=(64, 48), episodes_per_shard=2, progress=False)
    assert [p.name for p in result.shards] == ["robonet-baxter-00000.h5", "robonet-sawyer-00000.h5", "robonet-sawyer-00001.h5"]
    assert (result.episodes, result.frames, result.robots) == (4, 4 * T, {"sawyer": 3, "baxter": 1})
    assert result.masks == "none" and result.calibration == "none" and result.skipped == ()

    info = read_shard_info(out / "robonet-sawyer-00000.h5")
    assert info.views == ("cam1",) and info.image_size == (64, 48) and info.robot == "sawyer" and info.tasks == ("robonet",) * 2
    assert info.attrs["masks"] == "none" and info.attrs["calibration"] == "none" and info.attrs["source"] == "robonet"
    assert info.attrs["robonet_files"] == ["berkeley_sawyer_traj0.hdf5", "berkeley_sawyer_traj1.hdf5"]
    assert info.attrs["robonet_gripper_action"] == ["recorded", "recorded"]
    np.testing.assert_allclose(info.attrs["robonet_low_bound"], [LOW, LOW])

    episode = read_episode(out / "robonet-sawyer-00000.h5", 1)
    written = sawyer[1]
    span = HIGH - LOW
    np.testing.assert_allclose(episode.ee_state[:, :4], written.states[:, :4], rtol=1e-6)
    np.testing.assert_allclose(episode.ee_state[:, 4], (written.states[:, 4] + 1) / 2)  # [-1, 1] -> [0, 1]
    np.testing.assert_allclose(episode.ee_pose[:, :3], LOW[:3] + written.states[:, :3] * span[:3], rtol=1e-6)
    np.testing.assert_allclose(episode.actions[:, :4], written.actions[:, :4], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(episode.actions[:, 4], (written.actions[:, 4] + 1) / 2)
    np.testing.assert_allclose(episode.joints, written.qpos, rtol=1e-6)
    assert not episode.masks.any() and not episode.intrinsics.any() and not episode.extrinsics.any()
    assert episode.object_poses.shape == (T, 0, 7)

    baxter = read_episode(out / "robonet-baxter-00000.h5", 0)
    next_closed = autograsp.states[1:, 4] > 0.0  # autograsp: the gripper action is the next state's side of the midpoint
    np.testing.assert_array_equal(baxter.actions[:, 4], next_closed.astype(np.float32))
    assert read_shard_info(out / "robonet-baxter-00000.h5").attrs["robonet_gripper_action"] == ["imputed"]

    data = SequenceDataset(out, n_past=1, n_future=2, split="all")
    assert len(data) == 4 * (T - 2)
    sample = data[0]
    assert sample["images"].shape == (3, 48, 64, 3) and sample["masks"].shape == (3, 48, 64)
    assert sample["states"].shape == (3, 5) and sample["actions"].shape == (2, 5) and sample["robot"] == "baxter"
    np.testing.assert_allclose(sample["states"].numpy()[:, :4], autograsp.states[:3, :4], rtol=1e-6)
    expected = np.stack([cv2.resize(f, (64, 48), interpolation=cv2.INTER_AREA) for f in autograsp.frames[1, :3]])
    assert mean_abs_error(sample["images"].numpy(), expected) < 8
    assert dataset_info(out).episodes == 4

    with pytest.raises(ValueError, match="already holds 3 RoboNet shard"):
        convert_robonet(src, out, progress=False)


def test_masks_from_npz_and_calibration_file(tmp_path: Path) -> None:
    src = tmp_path / "robonet"
    src.mkdir()
    write_robonet(src / "a_traj0.hdf5")
    write_robonet(src / "a_traj1.hdf5", seed=1)
    masks_dir = tmp_path / "masks"
    masks_dir.mkdir()
    native = np.zeros((T, H, W), bool)
    native[:, 10:30, 20:60] = True  # at the stored frame size: resized with nearest-neighbour
    np.savez(masks_dir / "a_traj0.npz", cam0=native)
    small = np.zeros((T, 48, 64), np.uint8)
    small[:, :5] = 1  # at the output size, as 0/1 integers
    np.savez(masks_dir / "a_traj1.npz", masks=small)
    camera = Camera.look_at("cam0", (0.6, 0.2, 0.45), (0.0, 0.0, 0.05), 50.0, 320, 240)
    camera.save(tmp_path / "cam0.json")

    result = convert_robonet(src, tmp_path / "out", robot_masks=masks_dir, calibration=tmp_path / "cam0.json", progress=False)
    assert result.masks == "npz"
    first, second = (read_episode(result.shards[0], i) for i in range(2))
    expected = cv2.resize(native[0].astype(np.uint8), (64, 48), interpolation=cv2.INTER_NEAREST).astype(bool)
    np.testing.assert_array_equal(first.masks[:, 0], np.broadcast_to(expected, (T, 48, 64)))
    np.testing.assert_array_equal(second.masks[:, 0], small.astype(bool))
    np.testing.assert_allclose(first.intrinsics[0], camera.with_resolution(64, 48).K)
    np.testing.assert_allclose(first.extrinsics[0], camera.world_to_camera)
    info = read_shard_info(result.shards[0])
    assert info.attrs["masks"] == "npz" and info.attrs["masks_source"] == str(masks_dir)

    np.savez(masks_dir / "a_traj1.npz", masks=np.zeros((T, 7, 7), bool))
    with pytest.raises(RobonetFormatError, match=r"a_traj1.npz\[masks\]: robot masks must be"):
        convert_robonet(src, tmp_path / "out2", robot_masks=masks_dir, progress=False)
    (masks_dir / "a_traj1.npz").unlink()
    with pytest.raises(RobonetFormatError, match="no mask file for a_traj1.hdf5"):
        convert_robonet(src, tmp_path / "out3", robot_masks=masks_dir, progress=False)
    assert not list((tmp_path / "out3").glob("*.h5"))  # a failed conversion leaves no shards behind


def test_mask_provider_duplicate_names_and_degree_yaw_warning(tmp_path: Path) -> None:
    baxter_low, baxter_high = np.array([0.6, -0.5, -0.18, 15.0, -1.0]), np.array([0.8, -0.05, -0.03, 320.0, 1.0])
    path = write_robonet(tmp_path / "penn_baxter_traj0.hdf5", robot="baxter", low=baxter_low, high=baxter_high).path
    seen = []

    def provider(trajectory):
        seen.append(trajectory.path.name)
        masks = np.zeros((trajectory.length, 48, 64), bool)
        masks[:, 20:] = True
        return masks

    with pytest.warns(UserWarning, match=r"baxter: the yaw bounds span 305 .*probably in degrees"):
        result = convert_robonet(path, tmp_path / "out", robot_masks=provider, progress=False)
    assert seen == ["penn_baxter_traj0.hdf5"] and result.masks == "provider"
    episode = read_episode(result.shards[0], 0)
    assert episode.masks[:, 0, 20:].all() and not episode.masks[:, 0, :20].any()
    assert read_shard_info(result.shards[0]).attrs["masks_source"].endswith("provider")

    with pytest.raises(RobonetFormatError, match=r"penn_baxter_traj0.hdf5: robot masks from .*<lambda>: robot masks must be \[6, 48, 64\] or \[6, 64, 80\]"):
        convert_robonet(path, tmp_path / "out2", robot_masks=lambda t: np.zeros((t.length, 5, 5), bool), progress=False)

    (tmp_path / "copy").mkdir()
    (tmp_path / "copy" / path.name).write_bytes(path.read_bytes())
    with pytest.raises(ValueError, match="two RoboNet files are named penn_baxter_traj0.hdf5"):
        find_robonet_files([path, tmp_path / "copy"])


def test_skip_bad_leaves_out_broken_files_and_names_them(tmp_path: Path) -> None:
    src = tmp_path / "robonet"
    src.mkdir()
    write_robonet(src / "good_traj0.hdf5")
    (src / "junk_traj1.hdf5").write_bytes(b"\x00" * 64)
    with pytest.warns(UserWarning, match="skipping RoboNet file: .*junk_traj1.hdf5: not an HDF5 file"):
        result = convert_robonet(src, tmp_path / "out", skip_bad=True, progress=False)
    assert result.episodes == 1 and [p.name for p, _ in result.skipped] == ["junk_traj1.hdf5"]
    with pytest.raises(RobonetFormatError, match="junk_traj1.hdf5: not an HDF5 file"):
        convert_robonet(src, tmp_path / "out2", progress=False)
    with pytest.raises(ValueError, match="no RoboNet"):
        find_robonet_files(tmp_path / "out")


# ---------------------------------------------------------------------------------------------- CLI


def test_import_robonet_command_end_to_end(tmp_path: Path) -> None:
    src = tmp_path / "robonet"
    src.mkdir()
    write_robonet(src / "berkeley_sawyer_traj0.hdf5")
    write_robonet(src / "berkeley_sawyer_traj1.hdf5", seed=1)
    out = tmp_path / "shards"
    runner = CliRunner()

    result = runner.invoke(app, ["dataset", "import-robonet", str(src), "--out", str(out), "--camera", "1", "--image-size", "32x24"])
    assert result.exit_code == 0, result.output
    assert "2 episodes" in result.output and "masks: none" in result.output
    data = SequenceDataset(out, n_past=1, n_future=1, split="all")
    assert data.image_size == (32, 24) and data[0]["images"].shape == (2, 24, 32, 3)

    result = runner.invoke(app, ["dataset", "info", str(out)])
    assert result.exit_code == 0 and "sawyer" in result.output

    result = runner.invoke(app, ["dataset", "import-robonet", str(src), "--out", str(tmp_path / "x"), "--camera", "2"])
    assert result.exit_code == 1 and "camera 2 out of range" in result.output
    result = runner.invoke(app, ["dataset", "import-robonet", str(src), "--out", str(tmp_path / "y"), "--image-size", "64by48"])
    assert result.exit_code == 2 and "WxH" in result.output
    result = runner.invoke(app, ["dataset", "import-robonet", str(src), "--out", str(tmp_path / "z"), "--masks", str(tmp_path / "nowhere")])
    assert result.exit_code == 1 and "is not a folder" in result.output
