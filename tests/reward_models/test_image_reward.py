"""Image rewards (reward_models.image): videos, augmentation, training, checkpoints, reward."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from reward_models.checkpoint import CheckpointError, load_checkpoint, metadata_checksum, tensor_checksum
from reward_models.data import DataError
from reward_models.image.checkpoint import load_image_checkpoint, read_image_metadata
from reward_models.image.encoders import ImageEncoder, ResNet18Trunk, load_torchvision_weights
from reward_models.image.frames import (ImageAugmentConfig, augment_frames, find_videos, load_videos, read_video,
                                        to_tensor)
from reward_models.image.reward import ImageReward
from reward_models.image.synthetic import moving_square_videos
from reward_models.image.train import ImageTrainConfig, main, train

ROOT = Path(__file__).resolve().parents[2]
GRAPH_CHECKPOINT = ROOT / "reward_models" / "pretrained" / "xarm_reach.safetensors"


def write_mp4(path: Path, frames: np.ndarray) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    height, width = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (width, height))
    for frame in frames:
        writer.write(np.ascontiguousarray(frame[..., ::-1]))
    writer.release()


@pytest.fixture(scope="session")
def video_dir(tmp_path_factory):
    """10 moving-square mp4s of 64 px (2 in a failures/ folder, which training skips)."""
    root = tmp_path_factory.mktemp("videos")
    for index, video in enumerate(moving_square_videos(10, frames=20, size=64, seed=3)):
        write_mp4(root / ("failures" if index >= 8 else "demos") / f"v{index}.mp4", video)
    return root


def small_config(video_dir, out: Path, **overrides) -> ImageTrainConfig:
    options = dict(data=str(video_dir), output=str(out), image_size=32, iterations=6, frames_per_video=8,
                   videos_per_batch=3, learning_rate=1e-3, heldout_fraction=0.25, eval_every=3, progress=False)
    options.update(overrides)
    return ImageTrainConfig(**options)


@pytest.fixture(scope="session")
def image_checkpoint(video_dir, tmp_path_factory):
    return train(small_config(video_dir, tmp_path_factory.mktemp("image") / "xirl.safetensors"))


# ------------------------------------------------------------------------- videos


def test_videos_are_read_and_frames_of_other_sizes_resized(video_dir, tmp_path):
    frames = read_video(video_dir / "demos" / "v0.mp4", 32)
    assert frames.shape == (20, 32, 32, 3) and frames.dtype == np.uint8
    wide = np.zeros((6, 48, 80, 3), np.uint8)
    wide[:, :, 40:] = 255  # right half white: stays the right half after squashing
    write_mp4(tmp_path / "wide.mp4", wide)
    resized = read_video(tmp_path / "wide.mp4", 32)
    assert resized.shape == (6, 32, 32, 3)
    assert resized[:, :, :14].max() < 40 and resized[:, :, 18:].min() > 200
    assert read_video(video_dir / "demos" / "v0.mp4", 32, stride=2).shape[0] == 10


def test_folders_leave_out_failures_and_name_their_videos(video_dir):
    videos = load_videos(video_dir, 32)
    assert [v.name for v in videos] == [f"demos/v{i}.mp4" for i in range(8)]


def test_unreadable_and_unsupported_videos_are_refused_by_name(tmp_path):
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"\x00not a video" * 100)
    with pytest.raises(DataError, match="broken.mp4: cannot decode"):
        read_video(broken, 32)
    with pytest.raises(DataError, match=r"notes.txt: unsupported video file type '\.txt'"):
        read_video(tmp_path / "notes.txt", 32)
    folder = tmp_path / "set"
    write_mp4(folder / "ok.mp4", moving_square_videos(1, frames=4, size=32)[0])
    (folder / "clip.gif").write_bytes(b"GIF89a")
    with pytest.raises(DataError, match="clip.gif"):
        find_videos(folder)
    (folder / "clip.gif").unlink()
    (folder / "bad.mp4").write_bytes(b"junk")
    with pytest.raises(DataError, match="bad.mp4"):
        load_videos(folder, 32)
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="empty: no videos"):
        find_videos(tmp_path / "empty")


def test_augmentation_is_one_draw_per_video_and_seeded():
    frames = to_tensor(moving_square_videos(1, frames=5, size=32, seed=0)[0])
    config = ImageAugmentConfig(jitter_prob=1.0, grayscale_prob=0.0, blur_prob=1.0)
    a = augment_frames(frames, np.random.default_rng(4), config)
    b = augment_frames(frames, np.random.default_rng(4), config)
    assert a.shape == frames.shape and torch.equal(a, b)
    assert 0.0 <= float(a.min()) and float(a.max()) <= 1.0 and not torch.allclose(a, frames)
    grey = augment_frames(frames, np.random.default_rng(0), ImageAugmentConfig(grayscale_prob=1.0, jitter_prob=0.0))
    assert torch.allclose(grey[:, 0], grey[:, 1]) and torch.allclose(grey[:, 1], grey[:, 2])
    assert torch.equal(augment_frames(frames, np.random.default_rng(0), ImageAugmentConfig(enabled=False)), frames)
    with pytest.raises(ValueError, match="grayscale_prob"):
        ImageAugmentConfig(grayscale_prob=2.0)


# ------------------------------------------------------------------------- training


def test_same_seed_gives_the_same_weights(video_dir, image_checkpoint, tmp_path):
    again = train(small_config(video_dir, tmp_path / "again.safetensors"))
    other = train(small_config(video_dir, tmp_path / "other.safetensors", seed=1))
    first = read_image_metadata(image_checkpoint)
    assert read_image_metadata(again)["tensor_sha256"] == first["tensor_sha256"]
    assert read_image_metadata(other)["tensor_sha256"] != first["tensor_sha256"]


def test_training_logs_heldout_tau_and_records_provenance(image_checkpoint):
    meta = read_image_metadata(image_checkpoint)
    assert meta["kind"] == "image" and meta["method"] == "xirl"
    assert meta["model"] == {"name": "small_cnn", "embedding_size": 32, "image_size": 32}
    training = meta["training"]
    assert [h["iteration"] for h in training["heldout_history"]] == [0, 3, 6]
    assert -1.0 <= training["heldout_kendall_tau"] <= 1.0
    assert len(meta["data"]["train_videos"]) == 6 and len(meta["data"]["heldout_videos"]) == 2
    log = (Path(image_checkpoint).parent / "xirl_logs" / "train_log.csv").read_text().splitlines()
    assert log[0].startswith("iteration,loss") and len(log) == 1 + 7


@pytest.mark.parametrize("method", ["tcn", "lifs"])
def test_other_methods_train_and_load(video_dir, tmp_path, method):
    path = train(small_config(video_dir, tmp_path / f"{method}.safetensors", method=method, iterations=2))
    reward = ImageReward.load(path)
    assert reward.method == method
    assert reward.predict(np.zeros((3, 50, 50, 3), np.uint8)).shape == (3,)


def test_config_errors_are_named(video_dir, tmp_path):
    with pytest.raises(ValueError, match="frames_per_video must be >= 6 for tcn"):
        train(small_config(video_dir, tmp_path / "t.safetensors", method="tcn", frames_per_video=4))
    with pytest.raises(ValueError, match="pretrained_weights .* need encoder resnet18"):
        train(small_config(video_dir, tmp_path / "t.safetensors", pretrained_weights=str(GRAPH_CHECKPOINT)))


def test_cli_trains_and_reports(video_dir, tmp_path, capsys):
    out = tmp_path / "cli.safetensors"
    code = main(["--method", "lifs", "--data", str(video_dir), "--output", str(out), "--image-size", "32",
                 "--iterations", "2", "--frames-per-video", "6", "--videos-per-batch", "2", "--no-progress",
                 "--no-augment-enabled"])
    assert code == 0 and out.is_file()
    assert "held-out Kendall's tau" in capsys.readouterr().out
    assert main(["--data", str(tmp_path / "missing"), "--output", str(tmp_path / "x.safetensors"), "--no-progress"]) == 2
    assert "no such folder of videos" in capsys.readouterr().err


# ------------------------------------------------------------------------- checkpoints


def test_reward_is_minus_distance_to_goal_over_scale(image_checkpoint):
    reward = ImageReward.load(image_checkpoint)
    frames = moving_square_videos(1, frames=6, size=64, seed=9)[0]
    embeddings = reward.embed(frames)
    goal = reward.checkpoint.goal_embedding.numpy()
    expected = -np.linalg.norm(embeddings - goal, axis=1) / reward.scale
    np.testing.assert_allclose(reward.predict(frames), expected, rtol=1e-5)
    np.testing.assert_allclose(reward.predict(frames[:1]), reward.predict(frames)[:1], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="uint8 RGB"):
        reward.predict(frames.astype(np.float32))


def test_wrong_kind_checkpoints_name_the_right_wrapper(image_checkpoint):
    with pytest.raises(CheckpointError, match="LearnedGraphReward"):
        load_image_checkpoint(GRAPH_CHECKPOINT)
    with pytest.raises(CheckpointError, match="LearnedImageReward"):
        load_checkpoint(image_checkpoint)


def _rewrite(source: Path, target: Path, edit_meta=None, edit_tensors=None, keep_tensor_sum=False) -> Path:
    from safetensors import safe_open
    from safetensors.torch import save_file

    with safe_open(str(source), framework="pt") as fh:
        meta = json.loads(fh.metadata()["graphirl"])
        tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    if edit_meta:
        edit_meta(meta)
    if edit_tensors:
        edit_tensors(tensors)
    if not keep_tensor_sum:
        meta["tensor_sha256"] = tensor_checksum(tensors)
    meta["metadata_sha256"] = metadata_checksum(meta)
    save_file(tensors, str(target), metadata={"graphirl": json.dumps(meta)})
    return target


def test_wrong_size_checkpoints_are_refused(image_checkpoint, tmp_path):
    def smaller(meta):
        meta["model"]["embedding_size"] = 16

    path = _rewrite(image_checkpoint, tmp_path / "small.safetensors", edit_meta=smaller)
    with pytest.raises(CheckpointError, match=r"wrong shapes .*head.weight: file \(32, 64\) vs model \(16, 64\)"):
        load_image_checkpoint(path)

    def extra(tensors):
        tensors["encoder.extra"] = torch.zeros(3)

    with pytest.raises(CheckpointError, match=r"unexpected \['encoder.extra'\]"):
        load_image_checkpoint(_rewrite(image_checkpoint, tmp_path / "extra.safetensors", edit_tensors=extra))

    def flip(tensors):
        tensors["goal_embedding"] = tensors["goal_embedding"] + 1.0

    with pytest.raises(CheckpointError, match="checksum"):
        load_image_checkpoint(_rewrite(image_checkpoint, tmp_path / "flip.safetensors", edit_tensors=flip,
                                       keep_tensor_sum=True))

    def resnet(meta):
        meta["model"]["name"] = "resnet18"

    with pytest.raises(CheckpointError, match="missing"):
        load_image_checkpoint(_rewrite(image_checkpoint, tmp_path / "resnet.safetensors", edit_meta=resnet))


def test_torchvision_weights_load_by_name_and_others_are_refused(tmp_path):
    torch.manual_seed(0)
    trunk = ResNet18Trunk()
    state = dict(trunk.state_dict())
    state["fc.weight"], state["fc.bias"] = torch.zeros(1000, 512), torch.zeros(1000)
    torch.save(state, tmp_path / "resnet18.pth")
    encoder = ImageEncoder("resnet18", 32, 112)
    load_torchvision_weights(encoder, tmp_path / "resnet18.pth")
    assert torch.equal(encoder.trunk.layer4[1].conv2.weight, trunk.layer4[1].conv2.weight)
    assert torch.equal(encoder.trunk.layer2[0].downsample[1].running_var, trunk.layer2[0].downsample[1].running_var)
    torch.save(ImageEncoder("small_cnn").state_dict(), tmp_path / "other.pth")
    with pytest.raises(ValueError, match="other.pth: not torchvision ResNet-18 weights: missing"):
        load_torchvision_weights(encoder, tmp_path / "other.pth")
    (tmp_path / "junk.pth").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.pth: not a torch weights file"):
        load_torchvision_weights(encoder, tmp_path / "junk.pth")
    with pytest.raises(ValueError, match="for the resnet18 encoder"):
        load_torchvision_weights(ImageEncoder("small_cnn"), tmp_path / "resnet18.pth")


def test_image_side_imports_no_simulator():
    import subprocess
    import sys

    code = """
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {"mujoco", "pymunk", "graphirl_envs", "gymnasium"}:
            raise ImportError(f"blocked import of {name}")
sys.meta_path.insert(0, Block())
from reward_models.image import checkpoint, encoders, frames, losses, reward, synthetic, train
print("ok")
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"
