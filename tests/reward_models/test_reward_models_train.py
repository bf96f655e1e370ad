"""Training: end to end on synthetic trajectories, reproducibility, logs, CLI, errors."""

from __future__ import annotations

import csv
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from reward_models.augment import AugmentConfig
from reward_models.checkpoint import read_metadata
from reward_models.data import BoxVideo, DataError, load_dataset, save_video
from reward_models.evaluate import evaluate
from reward_models.reward import LearnedReward
from reward_models.synthetic import push_videos
from reward_models.tcc import tcc_loss
from reward_models.train import TrainConfig, main, sample_frame_indices, split_videos, train

ROOT = Path(__file__).resolve().parents[2]


def tiny_config(data, out, **overrides) -> TrainConfig:
    config = TrainConfig(
        data=str(data),
        output=str(out / "r.safetensors"),
        frames_per_video=16,
        iterations=15,
        learning_rate=1e-4,
        eval_every=5,
        progress=False,
        tensorboard=False,
    )
    return replace(config, **overrides)


def test_end_to_end_reaches_high_kendall_tau_on_unseen_videos(trained, failure_dir):
    _, path = trained
    meta = read_metadata(path)
    history = meta["training"]["heldout_history"]
    assert [row["iteration"] for row in history] == [0, 400, 800]
    assert history[-1]["heldout_kendall_tau"] > history[0]["heldout_kendall_tau"] + 0.1
    assert meta["training"]["heldout_kendall_tau"] > 0.93
    # fresh videos from another seed, never seen in training
    unseen = push_videos(6, seed=123) + load_dataset(failure_dir)
    result = evaluate(LearnedReward.load(path), unseen, stride=3)
    assert result.kendall_tau > 0.85, result.summary()
    assert result.cycle_consistency > 0.6
    success, failure = result.reward_curves["success"], result.reward_curves["failure"]
    assert success["last_reward_mean"] > -0.2 > success["first_reward_mean"] - 0.5
    assert success["last_reward_mean"] - failure["last_reward_mean"] > 0.5


def test_checkpoint_records_config_data_split_and_versions(trained):
    config, path = trained
    meta = read_metadata(path)
    assert meta["training"]["config"]["iterations"] == 800
    assert meta["training"]["config"]["data"] == Path(config.data).name, "local paths are reduced to a name"
    assert "output" not in meta["training"]["config"]
    data = meta["data"]
    assert len(data["train_videos"]) == 20 and len(data["heldout_videos"]) == 4
    assert not set(data["train_videos"]) & set(data["heldout_videos"])
    assert data["sources"]["task"] == {"synthetic-push": 20}
    assert len(data["fingerprint"]) == 64
    assert {"torch", "numpy", "python", "graphirl_envs"} <= set(meta["versions"])
    assert meta["reward"]["default_distance"] == "l2"
    text = Path(path).read_bytes()[:20000].decode("latin-1")
    assert str(Path(config.data).parent) not in text, "checkpoint metadata must not contain local directories"


def test_logs_csv_and_tensorboard(trained):
    config, path = trained
    log_dir = Path(path).with_name("push_logs")
    rows = list(csv.DictReader(open(log_dir / "train_log.csv")))
    assert [int(r["iteration"]) for r in rows] == list(range(0, 801))
    evaluated = [r for r in rows if r["heldout_kendall_tau"]]
    assert [int(r["iteration"]) for r in evaluated] == [0, 400, 800]
    assert all(np.isfinite(float(r["loss"])) for r in rows[1:])
    assert list(log_dir.glob("events.out.tfevents.*")), "TensorBoard event file missing"


def test_a_rerun_into_the_same_logs_leaves_one_runs_events(demo_dir, tmp_path):
    for seed in (1, 2):
        train(tiny_config(demo_dir, tmp_path, seed=seed, iterations=2, tensorboard=True, overwrite=seed > 1))
    assert len(list((tmp_path / "r_logs").glob("events.out.tfevents.*"))) == 1


def test_training_on_boxes_of_several_detectors_is_warned_of(demo_dir, tmp_path):
    # A generated set's own folder: its detected boxes/ and the simulator's truth/ together.
    import dataclasses

    for folder, detector in (("boxes", "opencv-colour"), ("truth", "sim-projection")):
        for video in load_dataset(demo_dir)[:4]:
            save_video(tmp_path / "set" / folder / video.name,
                       dataclasses.replace(video, source=dataclasses.replace(video.source, detector=detector)))
    with pytest.warns(UserWarning, match=r"from 2 detectors .*point --data at its boxes/ folder"):
        train(tiny_config(tmp_path / "set", tmp_path, iterations=2, heldout_fraction=0.0))


def test_an_earlier_runs_logs_are_replaced_only_when_asked(demo_dir, tmp_path, capsys):
    logs = tmp_path / "shared_logs"
    logs.mkdir()
    (logs / "train_log.csv").write_text("iteration,loss\n1,0.5\n")
    (logs / "events.out.tfevents.1700000000.host.1.0").write_text("an earlier run")
    config = tiny_config(demo_dir, tmp_path, iterations=2, log_dir=str(logs))
    with pytest.raises(ValueError, match=r"log folder .*shared_logs holds 2 files of an earlier run \(events.out.*, "
                                         r"train_log.csv\); pass --overwrite"):
        train(config)
    assert main(["--data", config.data, "--output", config.output, "--log-dir", str(logs), "--iterations", "2",
                 "--no-tensorboard", "--no-progress"]) == 2
    assert "files of an earlier run" in capsys.readouterr().err
    assert (logs / "train_log.csv").read_text() == "iteration,loss\n1,0.5\n"
    assert not Path(config.output).exists()
    train(replace(config, overwrite=True))
    assert sorted(p.name for p in logs.iterdir()) == ["train_log.csv"]  # no tensorboard this time
    assert (logs / "train_log.csv").read_text().startswith("iteration,loss,seconds")


def test_outputs_that_cannot_be_written_are_refused_before_training(demo_dir, tmp_path, capsys):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a folder")
    config = tiny_config(demo_dir, tmp_path, iterations=2)
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for overrides, message in [({"output": str(a_file / "r.safetensors")}, "output: .*notes.txt is a file, so .* "
                                                                            "cannot be made"),
                               ({"log_dir": str(a_file)}, r"log folder \(log_dir\): .*notes.txt is a file, not a"),
                               ({"log_dir": str(a_file / "logs")}, "notes.txt is a file, so .* cannot be made"),
                               ({"output": str(tmp_path / "dangling" / "r.safetensors")},
                                "dangling is a symbolic link that leads nowhere")]:
        with pytest.raises(ValueError, match=message):
            train(replace(config, **overrides))
    assert main(["--data", config.data, "--output", str(a_file / "r.safetensors"), "--iterations", "2"]) == 2
    assert "is a file, so" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "notes.txt"]  # nothing trained or written


def test_an_existing_checkpoint_is_replaced_only_when_asked(demo_dir, tmp_path, capsys):
    config = tiny_config(demo_dir, tmp_path, seed=1, iterations=2)
    path = train(config)
    before = path.read_bytes()
    with pytest.raises(ValueError, match=r"r.safetensors exists; pass --overwrite \(overwrite=True\)"):
        train(replace(config, seed=2))
    assert main(["--data", config.data, "--output", str(path), "--iterations", "2", "--no-tensorboard"]) == 2
    assert "exists; pass --overwrite" in capsys.readouterr().err
    assert path.read_bytes() == before
    train(replace(config, seed=2, overwrite=True))
    assert path.read_bytes() != before


def test_same_seed_same_checkpoint_other_seed_other(demo_dir, tmp_path):
    first = train(tiny_config(demo_dir, tmp_path / "a", seed=5))
    second = train(tiny_config(demo_dir, tmp_path / "b", seed=5))
    third = train(tiny_config(demo_dir, tmp_path / "c", seed=6))
    a, b, c = load_file(first), load_file(second), load_file(third)
    assert all((a[k] == b[k]).all() for k in a), "same seed must give bit-identical weights"
    assert any(not (a[k] == c[k]).all() for k in a)
    assert read_metadata(first)["data"]["heldout_videos"] == read_metadata(second)["data"]["heldout_videos"]


@pytest.mark.parametrize("loss", ["classification", "regression_variance"])
def test_loss_variants_and_mlp_ablation_train(demo_dir, tmp_path, loss, monkeypatch):
    import reward_models.train as train_module

    used = []

    def recording_loss(*args, **kwargs):
        used.append(kwargs.get("loss"))
        return tcc_loss(*args, **kwargs)

    monkeypatch.setattr(train_module, "tcc_loss", recording_loss)
    path = train(tiny_config(demo_dir, tmp_path, loss=loss, model="mlp" if loss == "classification" else "interaction"))
    assert used and set(used) == {loss}  # the loss asked for is the one trained with
    meta = read_metadata(path)
    assert np.isfinite(meta["training"]["final_loss"])
    assert meta["training"]["config"]["loss"] == loss
    reward = LearnedReward.load(path)
    assert reward.checkpoint.encoder.config()["name"] == ("mlp" if loss == "classification" else "interaction")


def test_unsuccessful_videos_are_not_trained_on(tmp_path):
    for video in push_videos(3, seed=0) + push_videos(2, seed=1, success=False):
        save_video(tmp_path / "data" / video.name, video)
    path = train(tiny_config(tmp_path / "data", tmp_path, heldout_fraction=0.0))
    data = read_metadata(path)["data"]
    assert data["skipped_unsuccessful"] == 2
    assert sorted(data["train_videos"]) == ["push_000", "push_001", "push_002"]


def test_bad_data_sets_raise_clear_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="empty data set"):
        train(tiny_config(tmp_path / "empty", tmp_path))
    one = push_videos(1)[0]
    save_video(tmp_path / "one" / "v", one)
    with pytest.raises(DataError, match="1 training videos, fewer than videos_per_batch=2"):
        train(tiny_config(tmp_path / "one", tmp_path))
    save_video(tmp_path / "mixed" / "a", one)
    two_nodes = BoxVideo(one.boxes[:, :2], one.mask[:, :2], ("gripper", "object"), 25.0, one.source)
    save_video(tmp_path / "mixed" / "b", two_nodes)
    with pytest.raises(DataError, match="mismatched data set"):
        train(tiny_config(tmp_path / "mixed", tmp_path))
    with pytest.raises(ValueError, match="videos_per_batch must be >= 2"):
        train(tiny_config(tmp_path / "one", tmp_path, videos_per_batch=1))


@pytest.mark.parametrize("field, value, message", [
    ("hidden_size", 0, "hidden_size must be >= 1, got 0"),
    ("embedding_size", 0, "embedding_size must be >= 1, got 0"),
    ("variance_lambda", float("nan"), "variance_lambda must be a finite number >= 0, got nan"),
    ("eval_max_pairs", -1, r"eval_max_pairs must be >= 0 \(0: all pairs\), got -1"),
    ("torch_threads", -2, r"torch_threads must be from 0 \(torch's choice\) to \d+ \(this machine's cores\), got -2"),
    ("torch_threads", 100000, r"torch_threads must be from 0 .* got 100000"),
    ("seed", -1, r"seed must be from 0 to 2\*\*63 - 1, got -1"),
    ("seed", 2**70, r"seed must be from 0 to 2\*\*63 - 1"),
    ("temperature", float("inf"), "temperature must be a finite number > 0, got inf"),
    ("learning_rate", float("inf"), "learning_rate must be a finite number > 0, got inf"),
    ("weight_decay", float("nan"), "weight_decay must be a finite number >= 0, got nan"),
    ("role_swap_weight", float("inf"), "role_swap_weight must be a finite number >= 0, got inf"),
])
def test_config_errors_name_their_option_before_any_data_is_read(tmp_path, field, value, message):
    # No data under tmp_path: the config is checked first.
    with pytest.raises(ValueError, match=message):
        train(tiny_config(tmp_path / "nothing", tmp_path, **{field: value}))


def test_videos_training_cannot_use_are_named(tmp_path):
    videos = push_videos(3, seed=0)
    short = videos[0]
    save_video(tmp_path / "short" / "a", BoxVideo(short.boxes[:1], short.mask[:1], short.node_names, 25.0, short.source))
    for video in videos[1:]:
        save_video(tmp_path / "short" / video.name, video)
    with pytest.raises(DataError, match=r"fewer than 2 frames cannot be aligned: \['a'\]"):
        train(tiny_config(tmp_path / "short", tmp_path))
    blind_mask = short.mask.copy()
    blind_mask[-1] = False
    save_video(tmp_path / "blind" / "b", BoxVideo(short.boxes, blind_mask, short.node_names, 25.0, short.source))
    for video in videos[1:]:
        save_video(tmp_path / "blind" / video.name, video)
    with pytest.raises(DataError, match=r"no node is visible in the last frame of \['b'\]"):
        train(tiny_config(tmp_path / "blind", tmp_path))


def test_heldout_data_that_overlaps_the_training_data_is_refused(tmp_path):
    videos = push_videos(4, seed=0)
    for video in videos:
        save_video(tmp_path / "data" / video.name, video)
    save_video(tmp_path / "heldout" / "renamed_copy", videos[2])
    with pytest.raises(DataError, match=r"1 held-out videos are also in the training data .*\['renamed_copy'\]"):
        train(tiny_config(tmp_path / "data", tmp_path, heldout_data=str(tmp_path / "heldout")))
    # The simulator-box copy of a training episode: other boxes, the same recorded episode.
    import dataclasses

    episode = dict(seed=0, attempt=7)
    for attempt, video in enumerate(videos):
        save_video(tmp_path / "boxes" / video.name, dataclasses.replace(video, extra=dict(episode, attempt=attempt)))
    truth = dataclasses.replace(videos[1], boxes=np.clip(videos[1].boxes + 0.002, 0, 1), extra=dict(episode, attempt=1))
    save_video(tmp_path / "truth" / "push_1", truth)
    with pytest.raises(DataError, match=r"1 held-out videos are also in the training data .*\['push_1'\]"):
        train(tiny_config(tmp_path / "boxes", tmp_path, heldout_data=str(tmp_path / "truth")))
    save_video(tmp_path / "later" / "push_1", dataclasses.replace(truth, extra=dict(seed=1, attempt=1)))  # another set
    assert train(tiny_config(tmp_path / "boxes", tmp_path, heldout_data=str(tmp_path / "later"), iterations=2))


def test_split_keeps_one_episode_from_two_box_sources_on_one_side():
    videos = push_videos(10, seed=0)
    copies = [BoxVideo(v.boxes, v.mask, v.node_names, v.fps, v.source, name=f"{folder}/{v.name}")
              for v in videos for folder in ("boxes", "truth")]
    for seed in range(5):
        train_videos, heldout = split_videos(copies, 0.2, np.random.default_rng(seed), min_train=2)
        held = {Path(v.name).name for v in heldout}
        assert held and not held & {Path(v.name).name for v in train_videos}
        assert len(train_videos) + len(heldout) == 20
    # About the fraction asked for: pairs are held out until 4 of the 20 videos are.
    assert len(split_videos(copies, 0.2, np.random.default_rng(0), min_train=2)[1]) == 4
    # A large fraction never takes a pair that would leave fewer than min_train.
    mixed = copies[:4] + videos[2:5]  # 2 episodes as pairs, 3 single: 7 videos
    for seed in range(40):
        train_videos, heldout = split_videos(mixed, 0.9, np.random.default_rng(seed), min_train=2)
        assert len(train_videos) >= 2 and len(heldout) >= 2, seed
    # Episodes numbered alike in different classes (the authors' <class>/<video>
    # layout) are different episodes.
    classes = [BoxVideo(v.boxes, v.mask, v.node_names, v.fps, v.source, name=f"{c}/{i}")
               for c in ("gripper", "longstick") for i, v in enumerate(videos)]
    train_videos, heldout = split_videos(classes, 0.1, np.random.default_rng(0), min_train=2)
    assert len(heldout) == 2 and len(train_videos) == 18
    # Names unique: the same split as ever (the permutation of the videos).
    train_videos, heldout = split_videos(videos, 0.2, np.random.default_rng(0), min_train=2)
    order = np.random.default_rng(0).permutation(10)
    assert [v.name for v in heldout] == [videos[i].name for i in sorted(order[:2])]


def test_frame_sampling_covers_the_video_in_order():
    rng = np.random.default_rng(0)
    for length in (1, 5, 90, 91, 400):
        for _ in range(20):
            idx = sample_frame_indices(length, 90, rng)
            assert idx.shape == (90,) and idx.min() >= 0 and idx.max() <= length - 1
            assert (np.diff(idx) >= 0).all()
            segment = np.floor(np.arange(90) * length / 90).astype(int)
            assert (idx >= segment).all(), "frame k lies in the k-th of 90 equal segments"
    long = sample_frame_indices(900, 90, rng)
    assert long[0] < 10 and long[-1] >= 890
    # Random inside each segment: every offset in a 10-frame segment turns up, and
    # no two draws are the same.
    draws = np.stack([sample_frame_indices(900, 90, rng) for _ in range(50)])
    offsets = draws - np.arange(90) * 10
    assert offsets.min() >= 0 and offsets.max() <= 9 and set(offsets.ravel()) == set(range(10))
    assert len({tuple(d) for d in draws}) == 50


def test_split_holds_out_at_least_two_and_leaves_enough_to_train():
    videos = push_videos(10, seed=0)
    train_videos, heldout = split_videos(videos, 0.1, np.random.default_rng(0), min_train=2)
    assert len(heldout) == 2 and len(train_videos) == 8
    train_videos, heldout = split_videos(videos[:3], 0.5, np.random.default_rng(0), min_train=2)
    assert heldout == [] and len(train_videos) == 3
    # A fraction that would leave too few to train holds out all it can, not none.
    train_videos, heldout = split_videos(videos[:8], 0.99, np.random.default_rng(0), min_train=2)
    assert len(heldout) == 6 and len(train_videos) == 2


def test_an_eval_stride_longer_than_held_out_videos_is_refused_before_training(tmp_path):
    for video in push_videos(10, seed=0, num_frames=20):
        save_video(tmp_path / "data" / video.name, video)
    with pytest.raises(DataError, match=r"has 20 frames, and alignment needs 2 \(eval_stride=20 keeps 1 of them"):
        train(tiny_config(tmp_path / "data", tmp_path, eval_stride=20))


def test_config_refuses_a_directory_as_output_and_non_finite_augmentation(tmp_path):
    with pytest.raises(ValueError, match="is a directory; name the checkpoint file"):
        train(tiny_config(tmp_path / "nothing", tmp_path, output=str(tmp_path)))
    with pytest.raises(ValueError, match="output must name the checkpoint file to write, got an empty path"):
        train(tiny_config(tmp_path / "nothing", tmp_path, output=""))
    with pytest.raises(ValueError, match="data must name a folder of videos"):
        train(tiny_config("", tmp_path))
    for field in ("shift_low", "shift_high", "box_noise_std"):
        with pytest.raises(ValueError, match=f"augmentation {field} must be a finite number, got nan"):
            AugmentConfig(**{field: float("nan")})


def test_cli_trains_from_a_directory(demo_dir, tmp_path):
    out = tmp_path / "cli.safetensors"
    command = [
        sys.executable, "-m", "reward_models.train", "--data", str(demo_dir), "--output", str(out),
        "--iterations", "10", "--frames-per-video", "12", "--eval-every", "5", "--no-progress", "--no-tensorboard",
        "--augment-vflip-prob", "0", "--model", "mlp", "--seed", "2", "--torch-threads", "1",
    ]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout and "held-out Kendall's tau" in done.stdout
    meta = read_metadata(out)["data"]  # the split is said even with --no-progress
    assert f"({len(meta['train_videos'])} training videos, {len(meta['heldout_videos'])} held out" in done.stdout
    config = read_metadata(out)["training"]["config"]
    assert config["model"] == "mlp" and config["augment"]["vflip_prob"] == 0.0 and config["seed"] == 2


def test_cli_reports_errors_without_a_traceback(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main(["--data", str(tmp_path / "empty"), "--output", str(tmp_path / "x.safetensors"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "graphirl-train-reward: error:" in err and "empty data set" in err
    with pytest.raises(SystemExit):
        main(["--data", str(tmp_path), "--loss", "hinge"])


def test_console_scripts_point_at_the_cli_entries(capsys):
    from importlib.metadata import entry_points

    from reward_models import evaluate as evaluate_module
    from reward_models import extras

    scripts = {ep.name: ep for ep in entry_points(group="console_scripts")}
    # graphirl-train-reward starts without torch (to name the missing extra), then runs main.
    assert scripts["graphirl-train-reward"].load() is extras.train_reward_command
    with pytest.raises(SystemExit) as exited:
        extras.train_reward_command(["--help"])
    assert exited.value.code == 0 and "--frames-per-video" in capsys.readouterr().out
    assert scripts["graphirl-eval-reward"].load() is evaluate_module.main


def test_role_swap_hinge_trains_and_is_recorded(demo_dir, tmp_path):
    names = list(load_dataset(demo_dir)[0].node_names)
    plain = train(tiny_config(demo_dir, tmp_path / "plain", seed=3))
    swapped = train(tiny_config(demo_dir, tmp_path / "swap", seed=3, role_swap=(names[0], names[1])))
    meta = read_metadata(swapped)
    assert meta["training"]["config"]["role_swap"] == [names[0], names[1]]
    assert np.isfinite(meta["training"]["final_loss"])
    a, b = load_file(plain), load_file(swapped)
    assert any(not (a[k] == b[k]).all() for k in a), "the hinge must change the training"
    # A zero weight is the plain TCC loss, bit for bit.
    zero = train(tiny_config(demo_dir, tmp_path / "zero", seed=3, role_swap=(names[0], names[1]), role_swap_weight=0.0))
    c = load_file(zero)
    assert all((a[k] == c[k]).all() for k in a)


def test_role_swap_names_are_checked(demo_dir, tmp_path):
    with pytest.raises(ValueError, match="not nodes of the data"):
        train(tiny_config(demo_dir, tmp_path, role_swap=("gripper", "teapot")))
    with pytest.raises(ValueError, match="role_swap must name two different nodes"):
        train(tiny_config(demo_dir, tmp_path, role_swap=("gripper",)))
    with pytest.raises(ValueError, match="role_swap must name two different nodes"):
        train(tiny_config(demo_dir, tmp_path, role_swap=("goal", "goal")))


def test_scale_ignores_leading_frames_where_nothing_was_detected():
    import torch

    from reward_models.models import build_encoder
    from reward_models.train import goal_and_scales

    torch.manual_seed(0)
    encoder = build_encoder("interaction", 3, 16, 8)
    videos = push_videos(6, seed=0)
    blinded = []
    for k, v in enumerate(videos):
        mask = v.mask.copy()
        mask[: 3 * (k % 2)] = False  # every other video: nothing seen in its first 3 frames
        blinded.append(BoxVideo(v.boxes, mask, v.node_names, v.fps, v.source, name=v.name))
    trimmed = [BoxVideo(v.boxes[3 * (k % 2):], v.mask[3 * (k % 2):], v.node_names, v.fps, v.source, name=v.name)
               for k, v in enumerate(videos)]
    with torch.no_grad():
        goal, scales = goal_and_scales(encoder, blinded)
        goal_trimmed, scales_trimmed = goal_and_scales(encoder, trimmed)
        _, scales_seen = goal_and_scales(encoder, videos)
    torch.testing.assert_close(goal, goal_trimmed)
    assert scales == pytest.approx(scales_trimmed, rel=1e-6)
    assert scales["l2"] != pytest.approx(scales_seen["l2"], rel=1e-3)  # the trim did matter


def test_sampled_frame_times_are_normalised_to_the_whole_video(tmp_path):
    # TCC aligns by time as a fraction of the video: 0 at its first frame, 1 at its last.
    from reward_models.train import Trainer

    videos = push_videos(3, seed=0)
    shortest = min(v.num_frames for v in videos)
    config = tiny_config(tmp_path, tmp_path, frames_per_video=shortest)
    trainer = Trainer(config, videos, np.random.default_rng(0))
    _, _, times = trainer.sample_batch()
    assert times.shape == (2, shortest)
    assert torch.all(times[:, 0] >= 0) and torch.all(times <= 1)
    for row in times:
        assert torch.all(torch.diff(row) >= 0)
    short = next(v for v in videos if v.num_frames == shortest)
    trainer.videos = [short, short]
    _, _, times = trainer.sample_batch()
    np.testing.assert_allclose(times.numpy(), np.tile(np.linspace(0, 1, shortest), (2, 1)), atol=1e-6)


def test_role_swap_hinge_swaps_the_mask_with_the_nodes_and_holds_its_margin_fixed(tmp_path):
    from reward_models.features import graph_features, swapped_order
    from reward_models.train import Trainer

    videos = push_videos(2, seed=0)
    config = tiny_config(tmp_path, tmp_path, role_swap=("gripper", "object"), role_swap_weight=1.0, role_swap_from=0.0)
    trainer = Trainer(config, videos, np.random.default_rng(0))
    boxes = np.stack([v.boxes[np.linspace(0, v.num_frames - 1, 5).astype(int)] for v in videos])  # (B=2, T=5, N, 4)
    mask = np.ones(boxes.shape[:3], bool)
    mask[:, :, 0] = False  # the gripper unseen: swapped, the object is the unseen one
    batch, frames, nodes = mask.shape
    features = torch.from_numpy(graph_features(boxes, mask))
    flat_mask = torch.from_numpy(mask.reshape(-1, nodes))
    times = torch.linspace(0, 1, frames).repeat(batch, 1)
    embeddings = trainer.encoder(features.reshape(batch * frames, nodes, -1), flat_mask)
    hinge = trainer._role_swap_hinge(features, flat_mask, times, embeddings)

    order = swapped_order(nodes, *trainer.swapped_nodes)
    swapped_mask = mask[:, :, order].reshape(-1, nodes)
    swapped = trainer.encoder(torch.from_numpy(graph_features(boxes[:, :, order], mask[:, :, order])).reshape(
        batch * frames, nodes, -1), torch.from_numpy(swapped_mask))
    per_video = embeddings.reshape(batch, frames, -1)
    margin = (per_video[:, 0] - per_video[:, -1]).norm(dim=-1).mean()
    expected = torch.relu(margin.detach() - (swapped - embeddings).norm(dim=-1)).mean()
    assert float(hinge.detach()) > 0 and float(hinge.detach()) == pytest.approx(float(expected.detach()), rel=1e-5)
    # The margin is a target, not trained: the gradient is that of a constant margin.
    grads = torch.autograd.grad(hinge, list(trainer.encoder.parameters()), retain_graph=True)
    expected_grads = torch.autograd.grad(expected, list(trainer.encoder.parameters()))
    for got, want in zip(grads, expected_grads):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)
