"""Faults and hostile inputs: concurrent runs on one output, demonstration files that
claim huge arrays, and training killed mid-write."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from reward_models.data import DataError, load_dataset, load_video, save_video, video_frames
from reward_models.synthetic import push_videos


def _tiny(tmp_path, demo_dir, **fields):
    from reward_models.train import TrainConfig

    values = dict(data=str(demo_dir), output=str(tmp_path / "push.safetensors"), iterations=3, frames_per_video=8,
                  eval_every=0, heldout_fraction=0.0, tensorboard=False, progress=False)
    values.update(fields)
    return TrainConfig(**values)


def _hold_in_child(config_fields: dict) -> subprocess.Popen:
    """A process that holds a training run's locks (as a running run does) until killed."""
    script = textwrap.dedent(f"""
        import sys, time
        from reward_models.train import TrainConfig, hold_run_outputs
        with hold_run_outputs(TrainConfig(**{config_fields!r})):
            print("held", flush=True)
            time.sleep(600)
    """)
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "held"
    return child


def test_a_second_training_run_on_the_same_output_is_refused_naming_the_first(demo_dir, tmp_path):
    from reward_models.run_lock import OutputInUse
    from reward_models.train import train

    config = _tiny(tmp_path, demo_dir)
    child = _hold_in_child({"data": config.data, "output": config.output})
    try:
        with pytest.raises(OutputInUse, match=rf"output .*push.safetensors is in use by another run \(pid {child.pid} "
                                              rf"on .*, started .*another --output"):
            train(config)
        assert not (tmp_path / "push.safetensors").exists()
        # Another output but the same log folder: refused too (the logs would mix).
        with pytest.raises(OutputInUse, match=rf"log folder .* is in use by another run \(pid {child.pid}"):
            train(_tiny(tmp_path, demo_dir, output=str(tmp_path / "other.safetensors"),
                        log_dir=str(tmp_path / "push_logs")))
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    # The kernel dropped the killed holder's lock; its owner file, left behind, blocks nothing.
    assert (tmp_path / ".push.safetensors.lock.owner").exists()
    assert train(config).exists()
    assert not (tmp_path / ".push.safetensors.lock.owner").exists()


def test_the_cli_reports_a_concurrent_run_without_a_traceback(demo_dir, tmp_path, capsys):
    from reward_models.train import main

    config = _tiny(tmp_path, demo_dir)
    child = _hold_in_child({"data": config.data, "output": config.output})
    try:
        code = main(["--data", config.data, "--output", config.output, "--iterations", "2", "--no-progress"])
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert code == 2
    err = capsys.readouterr().err
    assert f"pid {child.pid}" in err and "Traceback" not in err


def _bomb(path, frames: int, nodes: int = 3):
    """An .npz of a few KB whose zeros claim ``frames`` frames."""
    video = push_videos(1, seed=0)[0]
    save_video(path, video)
    boxes = np.zeros((frames, nodes, 4), np.float32)
    mask = np.zeros((frames, nodes), bool)
    with np.load(path) as npz:
        metadata = npz["metadata"]
    np.savez_compressed(path, boxes=boxes, mask=mask, metadata=metadata)
    return path


def test_a_tiny_npz_claiming_millions_of_frames_is_refused_from_its_headers(tmp_path, monkeypatch):
    path = _bomb(tmp_path / "bomb.npz", 3_000_000)
    assert path.stat().st_size < 200_000
    # Nothing may be decompressed beyond the headers: np.load's array reader must not run.
    monkeypatch.setattr(np.lib.format, "read_array", lambda *a, **k: pytest.fail("an array was read"))
    with pytest.raises(DataError, match=r"bomb.npz: 'boxes' has shape \(3000000, 3, 4\): 3000000 frames, more than "
                                        r"the 100000 a video may have"):
        load_video(path)
    with pytest.raises(DataError, match="3000000 frames"):
        load_dataset(tmp_path)
    with pytest.raises(DataError, match="3000000 frames"):
        video_frames(path)


def test_headers_that_disagree_or_claim_huge_nodes_or_metadata_are_refused(tmp_path):
    meta = np.array('{"format": "graphirl-boxes"}')
    np.savez(tmp_path / "mask.npz", boxes=np.zeros((5, 2, 4), np.float32), mask=np.zeros((9, 2), bool), metadata=meta)
    with pytest.raises(DataError, match=r"mask.npz: 'mask' must be a boolean \(5, 2\) .* says shape \(9, 2\)"):
        load_video(tmp_path / "mask.npz")
    np.savez(tmp_path / "nodes.npz", boxes=np.zeros((1, 300, 4), np.float32), mask=np.zeros((1, 300), bool),
             metadata=meta)
    with pytest.raises(DataError, match="300 nodes per frame"):
        load_video(tmp_path / "nodes.npz")
    np.savez(tmp_path / "meta.npz", boxes=np.zeros((2, 1, 4), np.float32), mask=np.ones((2, 1), bool),
             metadata=np.array("x" * 1_000_001))
    with pytest.raises(DataError, match="'metadata' must be a 0-d string array of at most 1000000 characters"):
        load_video(tmp_path / "meta.npz")
    np.savez(tmp_path / "kind.npz", boxes=np.zeros((2, 1, 4), np.complex64), mask=np.ones((2, 1), bool), metadata=meta)
    with pytest.raises(DataError, match="'boxes' must be a numeric .* dtype complex64"):
        load_video(tmp_path / "kind.npz")


def test_a_data_set_over_its_total_frame_limit_is_refused_before_loading(tmp_path, monkeypatch):
    for video in push_videos(4, seed=0):
        save_video(tmp_path / video.name, video)
    total = sum(video_frames(p) for p in tmp_path.glob("*.npz"))
    assert len(load_dataset(tmp_path, max_dataset_frames=total)) == 4
    monkeypatch.setattr(np.lib.format, "read_array", lambda *a, **k: pytest.fail("an array was read"))
    with pytest.raises(DataError, match=rf"4 videos of {total} frames in all, more than the {total - 1} a data set "
                                        r"may have .*longest: "):
        load_dataset(tmp_path, max_dataset_frames=total - 1)


def test_training_refuses_a_data_set_of_too_many_frames_at_once(demo_dir, tmp_path):
    from reward_models.train import main

    start = time.perf_counter()
    code = main(["--data", str(demo_dir), "--output", str(tmp_path / "r.safetensors"), "--max-dataset-frames", "100",
                 "--no-progress"])
    assert code == 2 and time.perf_counter() - start < 10
    assert not (tmp_path / "r.safetensors").exists()


def test_training_killed_mid_write_leaves_no_partial_checkpoint_and_a_rerun_says_what_to_do(demo_dir, tmp_path):
    """SIGKILL while the checkpoint's bytes are being written: the output path never
    holds them (the write goes to a hidden temporary file, then a rename), the killed
    run's lock blocks nobody, and a rerun names the leftover logs and the option that
    replaces them."""
    output = tmp_path / "push.safetensors"
    script = textwrap.dedent(f"""
        import os, signal, sys
        import safetensors.numpy
        from reward_models.train import main
        real = safetensors.numpy.save_file

        def killed_half_way(tensors, path, metadata=None):
            real(tensors, path, metadata=metadata)
            size = os.path.getsize(path)
            os.truncate(path, size // 2)
            os.kill(os.getpid(), signal.SIGKILL)

        safetensors.numpy.save_file = killed_half_way
        main(["--data", {str(demo_dir)!r}, "--output", {str(output)!r}, "--iterations", "3",
              "--frames-per-video", "8", "--heldout-fraction", "0", "--no-tensorboard", "--no-progress"])
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert run.returncode == -signal.SIGKILL, run.stderr
    assert not output.exists()
    partial = [p.name for p in tmp_path.iterdir() if p.name.startswith(".push.safetensors.") and p.suffix == ".tmp"]
    assert partial, "the kill should have left the temporary file"
    from reward_models.checkpoint import CheckpointError
    from reward_models.reward import LearnedReward

    with pytest.raises((CheckpointError, FileNotFoundError)):
        LearnedReward.load(output)
    from reward_models.train import main

    args = ["--data", str(demo_dir), "--output", str(output), "--iterations", "3", "--frames-per-video", "8",
            "--heldout-fraction", "0", "--no-tensorboard", "--no-progress"]
    rerun = subprocess.run([sys.executable, "-m", "reward_models.train", *args], capture_output=True, text=True,
                           timeout=120)
    assert rerun.returncode == 2
    assert "holds 1 files of an earlier run (train_log.csv); pass --overwrite" in rerun.stderr
    assert main(args + ["--overwrite"]) == 0
    assert LearnedReward.load(output).node_names


def test_training_killed_while_it_trains_blocks_no_later_run(demo_dir, tmp_path):
    output = tmp_path / "push.safetensors"
    args = ["--data", str(demo_dir), "--output", str(output), "--iterations", "100000", "--frames-per-video", "8",
            "--heldout-fraction", "0", "--no-tensorboard", "--no-progress"]
    child = subprocess.Popen([sys.executable, "-m", "reward_models.train", *args], stderr=subprocess.PIPE)
    log = tmp_path / "push_logs" / "train_log.csv"
    try:
        deadline = time.monotonic() + 60
        while not (log.exists() and log.stat().st_size > 100):
            assert time.monotonic() < deadline and child.poll() is None, "training did not start"
            time.sleep(0.1)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert not output.exists()
    from reward_models.train import main

    args[args.index("100000")] = "3"
    assert main(args + ["--overwrite"]) == 0
    assert output.exists()
