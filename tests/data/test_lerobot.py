"""LeRobot datasets in and out of rac: real files in LeRobot's layouts, no mocks.

The v3.0 and v2.1 datasets of the reader tests are written here from the format's description (pyarrow and
OpenCV directly, not rac's writer), so the reader is checked against the format rather than against itself.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from rac_core.cli import app
from rac_core.data import (
    SequenceDataset,
    ShardWriter,
    SyntheticEpisodes,
    collect,
    read_episode,
    read_shard_info,
)
from rac_core.data.lerobot import (
    ColumnSpec,
    LerobotFormatError,
    LerobotMapping,
    LerobotReader,
    export_lerobot,
    import_lerobot,
)

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

FPS = 10
H, W = 32, 48  # stored frame size of the hand-written datasets (even, as yuv420p needs)
EPISODE_FIELDS = ("masks", "ee_pose", "ee_state", "joints", "gripper", "actions", "object_poses", "intrinsics", "extrinsics")


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0**2 / mse)


def assert_same_episode(original, converted, min_psnr: float) -> None:
    """Every field equal, images within ``min_psnr`` dB (they went through a lossy mp4)."""
    for name in EPISODE_FIELDS:
        np.testing.assert_array_equal(getattr(converted, name), getattr(original, name), err_msg=name)
    for name in ("robot", "variant", "seed", "camera_names", "task"):
        assert getattr(converted, name) == getattr(original, name), name
    assert (original.depth is None) == (converted.depth is None)
    if original.depth is not None:
        np.testing.assert_array_equal(converted.depth, original.depth)
    assert converted.images.shape == original.images.shape
    assert psnr(converted.images, original.images) >= min_psnr


# ---------------------------------------------------------------------------------------------- round trips


@pytest.fixture(scope="module")
def mujoco_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two 6-frame random-policy episodes of the so101 in the MuJoCo tabletop, collected with rac's collect API."""
    from rac_core.build import registered_spec
    from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig

    out = tmp_path_factory.mktemp("mujoco")
    spec, variant = registered_spec("so101")
    maker = RandomEpisodes(spec, policy=RandomPolicyConfig(length=6), variant=variant)
    collect(maker, episodes=2, out_dir=out, episodes_per_shard=2, workers=1, seed=3, progress=False)
    return out


def test_mujoco_episodes_round_trip_through_the_cli_and_train(mujoco_data: Path, tmp_path: Path) -> None:
    exported, imported = tmp_path / "lerobot", tmp_path / "back"
    result = CliRunner().invoke(app, ["dataset", "export", "--format", "lerobot", str(mujoco_data), str(exported), "--fps", "15"])
    assert result.exit_code == 0, result.output
    assert "2 episodes, 12 frames" in result.output
    info = json.loads((exported / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 15 and info["robot_type"] == "so101"
    assert info["features"]["observation.images.front"]["dtype"] == "video"
    assert info["features"]["observation.state"]["names"] == ["x", "y", "z", "yaw", "gripper"]
    assert (exported / "videos/observation.images.front/chunk-000/file-000.mp4").is_file()
    assert not list(tmp_path.glob(".lerobot.*.tmp")), "the temporary folder is renamed, not left behind"

    result = CliRunner().invoke(app, ["dataset", "import-lerobot", str(exported), str(imported)])
    assert result.exit_code == 0, result.output
    assert "masks: dataset, calibration: meta/rac.json" in result.output and "warning" not in result.output
    collected = next(mujoco_data.glob("*.h5"))
    originals = {e.seed: e for e in (read_episode(collected, i) for i in range(2))}
    shard = next(imported.glob("lerobot-*.h5"))
    assert read_shard_info(shard).attrs["lerobot_fps"] == 15
    for index in range(2):
        converted = read_episode(shard, index)
        assert_same_episode(originals[converted.seed], converted, min_psnr=30.0)

    tiny = tmp_path / "tiny.yaml"
    tiny.write_text("channels: [8, 8]\ng_dim: 8\nz_dim: 2\npredictor_dim: 8\nlatent_dim: 8\nn_future: 2\n")
    run = tmp_path / "run"
    result = CliRunner().invoke(app, ["train", "--data", str(imported), "--out", str(run), "--kind", "ra", "--batch-size", "2",
                                      "--steps", "2", "--config", str(tiny)])
    assert result.exit_code == 0, result.output
    assert "ra at step 2" in result.output


def test_synthetic_round_trip_across_many_files_with_depth(tmp_path: Path) -> None:
    make = SyntheticEpisodes(length=5, image_size=(16, 12), views=("front", "side"), joints=3, objects=2, depth=True)
    with ShardWriter(tmp_path / "shards" / "a.h5") as writer:
        for seed in range(5):
            writer.add(make(seed))
    # Tiny file limits: every episode gets its own data and video file, two files per chunk folder.
    export = export_lerobot(tmp_path / "shards", tmp_path / "lr", fps=5, data_files_size_in_mb=1e-6,
                            video_files_size_in_mb=1e-6, chunks_size=2, progress=False)
    assert export.episodes == 5 and export.frames == 25
    assert (tmp_path / "lr/data/chunk-002/file-000.parquet").is_file()
    assert (tmp_path / "lr/videos/observation.images.side/chunk-002/file-000.mp4").is_file()
    result = import_lerobot(tmp_path / "lr", tmp_path / "back", episodes_per_shard=2, progress=False)
    assert result.episodes == 5 and len(result.shards) == 3 and result.masks == "dataset"
    back = [read_episode(path, i) for path in result.shards for i in range(read_shard_info(path).episodes)]
    for original, converted in zip((make(seed) for seed in range(5)), back):
        assert_same_episode(original, converted, min_psnr=25.0)
    assert SequenceDataset(tmp_path / "back", n_past=1, n_future=4, split="all")[0]["images"].shape == (5, 12, 16, 3)


def test_export_refuses_odd_sizes_mixed_robots_and_an_existing_folder(tmp_path: Path) -> None:
    with ShardWriter(tmp_path / "odd" / "a.h5") as writer:
        writer.add(SyntheticEpisodes(length=3, image_size=(7, 6))(0))
    with pytest.raises(ValueError, match="even width and height"):
        export_lerobot(tmp_path / "odd", tmp_path / "out", progress=False)
    with ShardWriter(tmp_path / "mixed" / "a.h5") as writer:
        writer.add(SyntheticEpisodes(length=3, image_size=(8, 6))(0))
    with ShardWriter(tmp_path / "mixed" / "b.h5") as writer:
        writer.add(SyntheticEpisodes(length=3, image_size=(8, 6), views=("side",))(0))
    with pytest.raises(ValueError, match=r"b\.h5: views \('side',\)"):
        export_lerobot(tmp_path / "mixed", tmp_path / "out", progress=False)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(ValueError, match="already exists"):
        export_lerobot(tmp_path / "mixed" / "a.h5", tmp_path / "full", progress=False)
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------- hand-written datasets


def frames_of(episode: int, length: int) -> np.ndarray:
    """uint8 [L, H, W, 3]: smooth gradients and a moving block, distinct per episode (a lossy codec keeps them)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    out = np.empty((length, H, W, 3), np.uint8)
    for t in range(length):
        image = np.stack([60 + 120 * xx / W, 40 + 90 * episode + 80 * yy / H, 200 - 80 * xx / W], -1)
        image[6 + 2 * episode : 18 + 2 * episode, 4 + 5 * t : 16 + 5 * t] = (230, 50 + 100 * episode, 30)
        out[t] = image.astype(np.uint8)
    return out


def write_mp4(path: Path, frames: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
    assert writer.isOpened()
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))  # OpenCV takes BGR
    writer.release()


def png(image: np.ndarray) -> bytes:
    return cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))[1].tobytes()


def vector(name_list: list[str]) -> dict:
    return {"dtype": "float32", "shape": [len(name_list)], "names": name_list}


INDEX = {key: {"dtype": dtype, "shape": [1], "names": None} for key, dtype in
         (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"), ("index", "int64"), ("task_index", "int64"))}
LENGTHS = (4, 5)
TASKS = ("push the cube", "open the drawer")
STATE_NAMES = ["x", "y", "z", "yaw", "pitch", "gripper"]


def state_of(episode: int, length: int) -> np.ndarray:
    return (np.arange(length * 6, dtype=np.float32).reshape(length, 6) / 100 + episode).astype(np.float32)


def action_of(episode: int, length: int) -> np.ndarray:
    return (-np.arange(length * 6, dtype=np.float32).reshape(length, 6) / 1000 - episode).astype(np.float32)


def frame_table(episode: int, first_index: int, images: bool = False) -> dict:
    L = LENGTHS[episode]
    columns = {
        "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(state_of(episode, L).reshape(-1)), 6),
        "action": pa.array(action_of(episode, L).tolist(), type=pa.list_(pa.float32())),  # plain lists work too
        "timestamp": pa.array(np.arange(L, dtype=np.float32) / FPS),
        "frame_index": pa.array(np.arange(L, dtype=np.int64)),
        "episode_index": pa.array(np.full(L, episode, np.int64)),
        "index": pa.array(np.arange(first_index, first_index + L, dtype=np.int64)),
        "task_index": pa.array(np.full(L, episode, np.int64)),
    }
    if images:
        cells = [{"bytes": png(frame), "path": None} for frame in frames_of(episode, L)]
        columns["observation.image"] = pa.array(cells, type=pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    return columns


def write_v30(root: Path) -> Path:
    """A LeRobot v3.0 dataset of 2 episodes (4 and 5 frames) in one data file and one mp4, a 6-D state and action."""
    info = {
        "codebase_version": "v3.0", "robot_type": "so100_follower", "total_episodes": 2, "total_frames": sum(LENGTHS),
        "total_tasks": 2, "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "fps": FPS,
        "splits": {"train": "0:2"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": {
            "action": vector(STATE_NAMES),
            "observation.state": vector(STATE_NAMES),
            "observation.images.top": {"dtype": "video", "shape": [H, W, 3], "names": ["height", "width", "channels"],
                                       "info": {"video.fps": FPS, "video.codec": "mpeg4", "video.pix_fmt": "yuv420p"}},
            **INDEX,
        },
    }
    (root / "meta").mkdir(parents=True)
    (root / "meta/info.json").write_text(json.dumps(info))
    # Tasks as older LeRobot writes them with pandas: the strings are an unnamed index.
    meta = {"index_columns": ["__index_level_0__"], "columns": []}
    tasks = pa.table({"task_index": pa.array([0, 1], pa.int64()), "__index_level_0__": list(TASKS)})
    pq.write_table(tasks.replace_schema_metadata({b"pandas": json.dumps(meta).encode()}), root / "meta/tasks.parquet")
    tables = [pa.table(frame_table(0, 0)), pa.table(frame_table(1, LENGTHS[0]))]
    (root / "data/chunk-000").mkdir(parents=True)
    pq.write_table(pa.concat_tables(tables), root / "data/chunk-000/file-000.parquet")
    write_mp4(root / "videos/observation.images.top/chunk-000/file-000.mp4", np.concatenate([frames_of(0, 4), frames_of(1, 5)]))
    key = "videos/observation.images.top"
    episodes = {
        "episode_index": [0, 1], "tasks": [[TASKS[0]], [TASKS[1]]], "length": list(LENGTHS),
        "data/chunk_index": [0, 0], "data/file_index": [0, 0], "dataset_from_index": [0, 4], "dataset_to_index": [4, 9],
        f"{key}/chunk_index": [0, 0], f"{key}/file_index": [0, 0],
        f"{key}/from_timestamp": [0.0, 0.4], f"{key}/to_timestamp": [0.4, 0.9],
        "meta/episodes/chunk_index": [0, 0], "meta/episodes/file_index": [0, 0],
    }
    (root / "meta/episodes/chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(episodes), root / "meta/episodes/chunk-000/file-000.parquet")
    return root


def write_v21(root: Path) -> Path:
    """A LeRobot v2.1 dataset: one parquet and one mp4 per episode, jsonl metadata, plus a PNG image feature."""
    info = {
        "codebase_version": "v2.1", "robot_type": "koch", "total_episodes": 2, "total_frames": sum(LENGTHS), "total_tasks": 2,
        "total_videos": 2, "total_chunks": 1, "chunks_size": 1000, "fps": FPS, "splits": {"train": "0:2"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        "features": {
            "action": {"dtype": "float32", "shape": [6], "names": {"motors": STATE_NAMES}},  # the older dict-of-names form
            "observation.state": {"dtype": "float32", "shape": [6], "names": {"motors": STATE_NAMES}},
            "observation.images.top": {"dtype": "video", "shape": [H, W, 3], "names": ["height", "width", "channel"]},
            "observation.image": {"dtype": "image", "shape": [H, W, 3], "names": ["height", "width", "channel"]},
            **INDEX,
        },
    }
    (root / "meta").mkdir(parents=True)
    (root / "meta/info.json").write_text(json.dumps(info))
    (root / "meta/tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(TASKS)))
    (root / "meta/episodes.jsonl").write_text(
        "".join(json.dumps({"episode_index": e, "tasks": [TASKS[e]], "length": LENGTHS[e]}) + "\n" for e in range(2))
    )
    (root / "data/chunk-000").mkdir(parents=True)
    for episode in range(2):
        pq.write_table(pa.table(frame_table(episode, sum(LENGTHS[:episode]), images=True)), root / f"data/chunk-000/episode_{episode:06d}.parquet")
        write_mp4(root / f"videos/chunk-000/observation.images.top/episode_{episode:06d}.mp4", frames_of(episode, LENGTHS[episode]))
    return root


SO100 = LerobotMapping(ee_state=ColumnSpec.parse("observation.state:x,y,z,yaw,gripper"), actions=ColumnSpec.parse("action:0,1,2,3,5"))


@pytest.mark.parametrize("layout", ["v3.0", "v2.1"])
def test_reads_a_handwritten_dataset(tmp_path: Path, layout: str) -> None:
    root = (write_v30 if layout == "v3.0" else write_v21)(tmp_path / "ds")
    with LerobotReader(root) as reader:
        assert reader.info.codebase_version == layout and len(reader) == 2 and reader.tasks == {0: TASKS[0], 1: TASKS[1]}
        for episode in (1, 0):  # backwards: the video reader reopens the shared v3.0 mp4
            record = reader.read_episode(episode)
            L = LENGTHS[episode]
            np.testing.assert_array_equal(record.columns["observation.state"], state_of(episode, L))
            np.testing.assert_array_equal(record.columns["action"], action_of(episode, L))
            assert record.task == TASKS[episode] and record.length == L
            video = record.frames["observation.images.top"]
            assert video.shape == (L, H, W, 3) and psnr(video, frames_of(episode, L)) > 27
            assert psnr(video, frames_of(1 - episode, L)) < 20, "the episode's own frames, not its neighbour's"
            if layout == "v2.1":
                np.testing.assert_array_equal(record.frames["observation.image"], frames_of(episode, L))  # PNG: lossless

    mapping = LerobotMapping(ee_state=SO100.ee_state, actions=SO100.actions, cameras=("observation.images.top",))
    result = import_lerobot(root, tmp_path / "shards", mapping=mapping, image_size=(24, 16), progress=False)
    assert result.robot == ("so100_follower" if layout == "v3.0" else "koch") and result.masks == "none"
    assert result.calibration == "none" and result.views == ("top",)
    shard = result.shards[0]
    info = read_shard_info(shard)
    assert info.attrs["source"] == "lerobot" and info.attrs["lerobot_episode_index"] == [0, 1]
    assert json.loads(info.attrs["lerobot_mapping"])["ee_state"] == "observation.state:0,1,2,3,5"
    for episode in range(2):
        converted = read_episode(shard, episode)
        L = LENGTHS[episode]
        np.testing.assert_array_equal(converted.ee_state, state_of(episode, L)[:, [0, 1, 2, 3, 5]])
        np.testing.assert_array_equal(converted.actions, action_of(episode, L)[:-1, [0, 1, 2, 3, 5]])
        np.testing.assert_array_equal(converted.gripper, state_of(episode, L)[:, 5])
        assert converted.images.shape == (L, 1, 16, 24, 3) and not converted.masks.any()
        assert not converted.intrinsics.any() and np.isnan(converted.joints).all() and converted.task == TASKS[episode]
    assert read_episode(shard, 0).seed != read_episode(shard, 1).seed


def test_decodes_lerobots_default_av1_videos(tmp_path: Path) -> None:
    """LeRobot encodes AV1 (libsvtav1) by default. The fixture holds both episodes' frames of :func:`write_v30`
    (``frames_of``), encoded with PyAV's libsvtav1 at crf 20, yuv420p; OpenCV's FFmpeg decodes it."""
    root = write_v30(tmp_path / "ds")
    video = root / "videos/observation.images.top/chunk-000/file-000.mp4"
    video.write_bytes((Path(__file__).parents[1] / "fixtures/lerobot/av1_48x32_9frames.mp4").read_bytes())
    info = json.loads((root / "meta/info.json").read_text())
    info["features"]["observation.images.top"]["info"]["video.codec"] = "av1"
    (root / "meta/info.json").write_text(json.dumps(info))
    with LerobotReader(root) as reader:
        for episode in range(2):
            frames = reader.read_episode(episode, ["observation.images.top"]).frames["observation.images.top"]
            assert psnr(frames, frames_of(episode, LENGTHS[episode])) > 27


def test_masks_from_npz_and_calibration_from_a_camera_file(tmp_path: Path) -> None:
    from rac_core.camera import Camera

    root = write_v30(tmp_path / "ds")
    masks = tmp_path / "masks"
    masks.mkdir()
    for episode, L in enumerate(LENGTHS):
        np.savez(masks / f"episode_{episode:06d}.npz", top=np.arange(L * H * W).reshape(L, H, W) % 3 == 0)
    camera = Camera.look_at("top", eye=(0.0, -0.5, 0.5), target=(0.0, 0.0, 0.0), fovy_deg=45.0, width=W, height=H)
    camera.save(tmp_path / "top.json")
    result = import_lerobot(root, tmp_path / "shards", mapping=SO100, masks=masks, calibration=tmp_path / "top.json", progress=False)
    assert result.masks == "npz"
    converted = read_episode(result.shards[0], 1)
    np.testing.assert_array_equal(converted.masks[:, 0], np.arange(5 * H * W).reshape(5, H, W) % 3 == 0)
    np.testing.assert_allclose(converted.intrinsics[0], camera.K)


def test_mask_files_at_the_stored_size_are_resized_and_bad_ones_named(tmp_path: Path) -> None:
    root = write_v30(tmp_path / "ds")
    masks = tmp_path / "masks"
    masks.mkdir()
    for episode, L in enumerate(LENGTHS):  # integer 0/1 masks at the stored size, converted at half: resized nearest-neighbour
        left = np.zeros((L, H, W), dtype=np.uint8)
        left[..., : W // 2] = 1
        np.savez(masks / f"episode_{episode:06d}.npz", top=left)
    result = import_lerobot(root, tmp_path / "shards", mapping=SO100, masks=masks, image_size=(W // 2, H // 2), progress=False)
    converted = read_episode(result.shards[0], 0).masks[:, 0]
    assert converted.shape[1:] == (H // 2, W // 2) and converted[..., : W // 4].all() and not converted[..., W // 4 :].any()

    bad = masks / "episode_000001.npz"
    np.savez(bad, top=np.full((LENGTHS[1], H, W), 2, dtype=np.uint8))
    with pytest.raises(LerobotFormatError, match=r"episode 1: robot masks from .*masks: robot masks must be bool or 0/1 integers"):
        import_lerobot(root, tmp_path / "shards2", mapping=SO100, masks=masks, progress=False)
    bad.write_bytes(b"not a zip archive")
    with pytest.raises(LerobotFormatError, match=r"episode_000001\.npz: unreadable mask archive"):
        import_lerobot(root, tmp_path / "shards3", mapping=SO100, masks=masks, progress=False)


# ---------------------------------------------------------------------------------------------- refusals


def test_corrupt_info_json_and_unknown_version_are_named(tmp_path: Path) -> None:
    root = write_v30(tmp_path / "ds")
    info = root / "meta/info.json"
    text = info.read_text()
    info.write_text(text[: len(text) // 2])
    with pytest.raises(LerobotFormatError, match=r"meta/info\.json: not valid JSON"):
        LerobotReader(root)
    info.write_text(text.replace('"v3.0"', '"v9.9"'))
    with pytest.raises(LerobotFormatError, match=r"meta/info\.json: codebase_version is 'v9\.9'"):
        LerobotReader(root)
    info.write_text(text.replace('"fps": 10', '"fps": "fast"'))
    with pytest.raises(LerobotFormatError, match="'fps' must be a positive integer, got 'fast'"):
        LerobotReader(root)
    result = CliRunner().invoke(app, ["dataset", "import-lerobot", str(root), str(tmp_path / "out")])
    assert result.exit_code == 1 and "'fps' must be a positive integer" in result.output and "Traceback" not in result.output


def test_missing_video_file_is_named(tmp_path: Path) -> None:
    root = write_v30(tmp_path / "ds")
    video = root / "videos/observation.images.top/chunk-000/file-000.mp4"
    video.unlink()
    with pytest.raises(LerobotFormatError, match=f"video file {video} does not exist"):
        import_lerobot(root, tmp_path / "out", mapping=SO100, progress=False)
    assert not list((tmp_path / "out").glob("*.h5")), "a failed import leaves no shard behind"
    video.write_bytes(b"not a video")
    with pytest.raises(LerobotFormatError, match="cannot decode"):
        import_lerobot(root, tmp_path / "out", mapping=SO100, progress=False)


def test_wrong_shapes_and_frame_counts_are_refused(tmp_path: Path) -> None:
    root = write_v30(tmp_path / "ds")
    info_path = root / "meta/info.json"
    info = json.loads(info_path.read_text())
    with pytest.raises(LerobotFormatError, match=r"'observation\.state' has shape \[6\].*needs exactly 5 column\(s\), got 6; choose 5"):
        import_lerobot(root, tmp_path / "out", progress=False)  # rac's default mapping takes all of observation.state
    with pytest.raises(LerobotFormatError, match=r"info\.json: no feature 'observation\.pos' \(needed for rac's ee_state"):
        import_lerobot(root, tmp_path / "out", mapping=LerobotMapping(ee_state=ColumnSpec("observation.pos"), actions=SO100.actions),
                       progress=False)
    with pytest.raises(LerobotFormatError, match="'observation.state' has no column named 'roll'"):
        import_lerobot(root, tmp_path / "out", mapping=LerobotMapping(ee_state=ColumnSpec.parse("observation.state:x,y,z,roll,gripper"),
                                                                      actions=SO100.actions), progress=False)

    info["features"]["observation.state"]["shape"] = [5]
    info["features"]["observation.state"]["names"] = STATE_NAMES[:5]
    info_path.write_text(json.dumps(info))
    with pytest.raises(LerobotFormatError, match=r"column 'observation\.state' holds 6 value\(s\) per frame .* shape \[5\]"):
        import_lerobot(root, tmp_path / "out", mapping=LerobotMapping(actions=SO100.actions), progress=False)

    info["features"]["observation.state"] = vector(STATE_NAMES)
    info["features"]["observation.images.top"]["shape"] = [H, W + 2, 3]
    info_path.write_text(json.dumps(info))
    with pytest.raises(LerobotFormatError, match=rf"is {W}x{H} \(W x H\), but the feature's shape says {W + 2}x{H}"):
        import_lerobot(root, tmp_path / "out", mapping=SO100, progress=False)

    info["features"]["observation.images.top"]["shape"] = [H, W, 3]
    info_path.write_text(json.dumps(info))
    episodes = root / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(episodes)
    longer = table.set_column(table.column_names.index("length"), "length", pa.array([4, 6], pa.int64()))
    longer = longer.set_column(longer.column_names.index("dataset_to_index"), "dataset_to_index", pa.array([4, 10], pa.int64()))
    pq.write_table(longer, episodes)
    info["total_frames"] = 10
    info_path.write_text(json.dumps(info))
    with pytest.raises(LerobotFormatError, match="episode 1: 5 frame row\\(s\\), but the episode metadata says length 6"):
        import_lerobot(root, tmp_path / "out", mapping=SO100, progress=False)
    info["total_frames"] = 11
    info_path.write_text(json.dumps(info))
    with pytest.raises(LerobotFormatError, match="total_frames is 11, but the episodes' lengths add up to 10"):
        LerobotReader(root)


def test_cli_names_the_extra_when_pyarrow_is_missing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = write_v30(tmp_path / "ds")
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # what an environment without the package gives: ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    for args in (["dataset", "import-lerobot", str(root), str(tmp_path / "out")],
                 ["dataset", "export", "--format", "lerobot", str(tmp_path), str(tmp_path / "lr")]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 1, result.output
        assert "pip install 'rac-core[lerobot]'" in result.output and "Traceback" not in result.output
