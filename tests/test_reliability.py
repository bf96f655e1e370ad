"""Faults and hostile inputs: damaged videos, non-real actions, forking after a GL
context the package did not make, and ingestion or demo generation killed mid-write."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest

import graphirl_envs
from graphirl_envs.demos.ingest import IngestError, ingest, ingest_video, read_frames
from reward_models.data import DataError, load_dataset

ALL_IDS = sorted(e for e in gym.registry if e.startswith("GraphIRL/"))


# ------------------------------------------------------------------ damaged videos
@pytest.fixture(scope="module")
def noisy_mp4(tmp_path_factory) -> Path:
    """109 frames of a moving square on noise, as the demonstration generator writes its
    mp4s (MPEG-4 Part 2)."""
    from graphirl_envs.video import write_mp4

    rng = np.random.default_rng(0)
    frames = []
    for t in range(109):
        frame = np.full((96, 128, 3), 40, np.uint8)
        cv2.rectangle(frame, (10 + t // 2, 30), (30 + t // 2, 50), (255, 0, 0), -1)
        frames.append(frame + rng.integers(0, 30, frame.shape, dtype=np.uint8))
    path = tmp_path_factory.mktemp("videos") / "clip.mp4"
    write_mp4(path, frames, 25, codec="mp4v")
    return path


def _damaged(source: Path, target: Path, fraction: float, size: int, random: bool) -> Path:
    data = bytearray(source.read_bytes())
    start = int(len(data) * fraction)
    data[start:start + size] = np.random.default_rng(1).integers(0, 256, size, np.uint8).tobytes() if random else bytes(size)
    target.write_bytes(bytes(data))
    return target


def test_an_intact_video_reads_every_declared_frame(noisy_mp4):
    frames, fps = read_frames(noisy_mp4)
    assert len(list(frames)) == 109 and fps == 25.0


@pytest.mark.parametrize("size, random", [(2000, False), (50, True)])
def test_an_mp4_with_corrupted_middle_bytes_is_refused_naming_the_file(noisy_mp4, tmp_path, size, random):
    """Zeros over the middle stop OpenCV's decoder half-way (55 of 109 frames, read as a
    shorter success before); 50 random bytes it conceals, decoding all 109."""
    bad = _damaged(noisy_mp4, tmp_path / "bad.mp4", 0.5, size, random)
    with pytest.raises(IngestError, match=r"bad.mp4: decoding failed after \d+ of its 109 frames .*damaged"):
        list(read_frames(bad)[0])
    with pytest.raises(IngestError, match="bad.mp4"):
        ingest_video(bad, "push")


def test_a_damaged_or_cut_h264_video_is_refused_naming_the_file(noisy_mp4, tmp_path):
    """The H.264 the package writes for people to watch: its index is at the front
    (faststart), so a cut file opens and stops decoding half-way."""
    from graphirl_envs.video import write_mp4

    frames, _ = read_frames(noisy_mp4)
    h264 = tmp_path / "clip.mp4"
    write_mp4(h264, list(frames), 25)
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(h264.read_bytes()[: h264.stat().st_size // 2])
    zeros = _damaged(h264, tmp_path / "zeros.mp4", 0.5, 2000, False)
    for bad in (cut, zeros):
        with pytest.raises(IngestError, match=rf"{bad.name}: decoding failed after \d+ of its 109 frames .*damaged"):
            list(read_frames(bad)[0])


def test_a_cut_short_png_renamed_or_one_frame_video_is_refused(noisy_mp4, tmp_path):
    from graphirl_envs.video import write_mp4

    cut = tmp_path / "cut.mp4"
    cut.write_bytes(noisy_mp4.read_bytes()[: noisy_mp4.stat().st_size // 2])  # its index is at the end
    with pytest.raises(IngestError, match="cut.mp4: not a readable video"):
        read_frames(cut)
    still = tmp_path / "still.mp4"
    cv2.imwrite(str(tmp_path / "still.png"), np.zeros((32, 32, 3), np.uint8))
    shutil.copy(tmp_path / "still.png", still)
    with pytest.raises(IngestError, match="still.mp4: a still image, not a video"):
        read_frames(still)
    one = tmp_path / "one.mp4"
    write_mp4(one, [np.zeros((32, 32, 3), np.uint8)], 25)
    with pytest.raises(IngestError, match="one.mp4: 1 frame; a demonstration needs at least 2"):
        ingest_video(one, "push")


def test_a_cut_short_mkv_without_a_frame_count_is_refused_by_its_duration(tmp_path):
    import av

    whole = tmp_path / "whole.mkv"
    with av.open(str(whole), "w") as container:
        stream = container.add_stream("mpeg4", rate=25)
        stream.width, stream.height, stream.pix_fmt = 64, 48, "yuv420p"
        for t in range(60):
            frame = np.full((48, 64, 3), 40, np.uint8)
            frame[10:20, t % 50:t % 50 + 10] = 255
            container.mux(stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")))
        container.mux(stream.encode())
    with av.open(str(whole)) as container:
        assert container.streams.video[0].frames == 0  # mkv declares no frame count
    assert len(list(read_frames(whole)[0])) == 60
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(whole.read_bytes()[: int(whole.stat().st_size * 0.6)])
    with pytest.raises(IngestError, match=r"cut.mkv: its frames end at 1\.\d\d s, but its container says 2\.40 s"):
        list(read_frames(cut)[0])


# ------------------------------------------------------------------ actions
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_complex_string_and_object_actions_are_refused(env_id):
    env = gym.make(env_id, obs_mode="state") if "XArm" in env_id else gym.make(env_id)
    env.reset(seed=0)
    shape = env.action_space.shape
    for bad in (np.full(shape, 0.5 + 0.5j), np.full(shape, "0.5"), np.full(shape, 0.5, dtype=object),
                np.zeros(shape, bool)):
        with pytest.raises(ValueError, match="actions must be real numbers"):
            env.unwrapped.step(bad)
    env.unwrapped.step(np.zeros(shape, np.int64))  # integers are real numbers
    env.close()


# ------------------------------------------------------------------ fork after a foreign GL context
def _run(script: str, timeout: float = 180) -> subprocess.CompletedProcess:
    # Its own session, so that a hang takes its forked workers down with it.
    return subprocess.run([sys.executable, "-c", textwrap.dedent(script)], capture_output=True, text=True,
                          timeout=timeout, start_new_session=True)


FOREIGN_RENDER = """
    import graphirl_envs, mujoco
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    renderer = mujoco.Renderer(model, 16, 16)  # not through this package
    renderer.update_scene(mujoco.MjData(model))
    renderer.render()
    renderer.close()
"""


def test_forked_workers_after_a_foreign_mujoco_renderer_fail_clearly_instead_of_hanging():
    result = _run(FOREIGN_RENDER + """
    import gymnasium as gym
    vec = gym.make_vec("GraphIRL/XArmReach-v0", num_envs=2, vectorization_mode="async", image_size=32,
                       vector_kwargs={"context": "fork"})
    try:
        vec.reset(seed=0)
    except RuntimeError as exc:
        assert "MuJoCo EGL display" in str(exc) and "forkserver" in str(exc), exc
        print("refused")
    vec.close()
    vec = gym.make_vec("GraphIRL/XArmReach-v0", num_envs=2, vectorization_mode="async", image_size=32,
                       vector_kwargs={"context": "forkserver"})
    obs, _ = vec.reset(seed=0)
    assert obs["third_person"].shape == (2, 32, 32, 3)
    vec.close()
    print("ok")
    """)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.split() == ["refused", "ok"]


def test_a_fork_of_a_process_without_gl_state_renders():
    result = _run("""
    import os, graphirl_envs, gymnasium as gym
    from graphirl_envs import gl
    env = gym.make("GraphIRL/XArmReach-v0", image_size=32)
    assert gl.gl_state() is None, gl.gl_state()
    pid = os.fork()
    if pid == 0:
        env.reset(seed=0)
        os._exit(0)
    assert os.waitpid(pid, 0)[1] == 0
    env.reset(seed=0)  # the parent renders too, and now holds GL state
    assert gl.gl_state() == "this package's MuJoCo renderers"
    print("ok")
    """, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]


# ------------------------------------------------------------------ killed mid-write
@pytest.fixture(scope="module")
def reach_videos(tmp_path_factory) -> list[Path]:
    from graphirl_envs.demos.generate import HandDemoSettings, generate_hand_dataset

    root = tmp_path_factory.mktemp("reach")
    generate_hand_dataset("reach", root, videos=2, seed=1, settings=HandDemoSettings(), progress=False,
                          workers=1)
    return sorted((root / "reach" / "videos").glob("*.mp4"))


def test_ingestion_killed_mid_write_leaves_no_file_read_as_valid(reach_videos, tmp_path):
    """SIGKILL while the second input's file is half written: the data set holds the
    first, whole, and no partial file; a rerun names what is there and the option."""
    out = tmp_path / "out"
    script = f"""
    import os, signal
    import numpy as np
    from graphirl_envs.demos.ingest import main
    real, calls = np.savez_compressed, []

    def killed_half_way(file, **arrays):
        calls.append(1)
        real(file, **arrays)
        if len(calls) == 2:
            file.flush()
            os.ftruncate(file.fileno(), file.tell() // 2)
            os.kill(os.getpid(), signal.SIGKILL)

    np.savez_compressed = killed_half_way
    main({[str(p) for p in reach_videos]!r} + ["--task", "reach", "--out", {str(out)!r}, "--no-progress"])
    """
    result = _run(script, timeout=120)
    assert result.returncode == -signal.SIGKILL, result.stderr[-3000:]
    names = sorted(p.name for p in out.iterdir())
    assert len(names) == 2 and names[0].startswith(".")  # the partial one is a hidden temporary file
    (video,) = load_dataset(out)
    assert video.name == reach_videos[0].stem
    with pytest.raises(IngestError, match=rf"already holds \['{reach_videos[0].stem}.npz'\]; pass --overwrite"):
        ingest(reach_videos, "reach", out, progress=False)
    assert len(ingest(reach_videos, "reach", out, progress=False, overwrite=True)) == 2
    assert len(load_dataset(out)) == 2


def test_demo_generation_killed_mid_write_leaves_no_set_and_a_rerun_names_what_to_remove(tmp_path):
    out = tmp_path / "demos"
    args = ["hand", "--task", "reach", "--videos", "50", "--workers", "1", "--frame-size", "64", "--out", str(out),
            "--no-progress"]
    child = subprocess.Popen([sys.executable, "-m", "graphirl_envs.demos.generate", *args], stderr=subprocess.PIPE,
                             start_new_session=True)
    staging = out / ".reach.incomplete"
    try:
        deadline = time.monotonic() + 90
        while not list(staging.glob("**/*.npz")):
            assert time.monotonic() < deadline and child.poll() is None, "generation did not start writing"
            time.sleep(0.05)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    assert not (out / "reach").exists()  # nothing a training run would take for a whole set
    with pytest.raises(DataError, match="no such data directory"):
        load_dataset(out / "reach" / "boxes")
    rerun = subprocess.run([sys.executable, "-m", "graphirl_envs.demos.generate", *args], capture_output=True,
                           text=True, timeout=60)
    assert rerun.returncode != 0
    assert f"{staging} exists" in rerun.stderr and "delete that folder" in rerun.stderr
    shutil.rmtree(staging)
    args[args.index("50")] = "1"
    rerun = subprocess.run([sys.executable, "-m", "graphirl_envs.demos.generate", *args], capture_output=True,
                           text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert json.loads(rerun.stdout)["videos"] == 1 and len(load_dataset(out / "reach" / "boxes")) == 1
