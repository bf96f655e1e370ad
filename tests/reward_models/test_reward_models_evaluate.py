"""Evaluation metrics, plots and the evaluation command."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from scipy.stats import kendalltau

from reward_models.evaluate import (
    alignment_scores,
    evaluate,
    heldout_videos,
    kendall_tau,
    main,
    nearest_neighbours,
    progress_correlation,
    resample_curve,
)
from reward_models.reward import LearnedReward

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_kendall_tau_b_matches_scipy_with_ties():
    rng = np.random.default_rng(0)
    for _ in range(30):
        n = int(rng.integers(3, 40))
        x = np.arange(n)
        y = rng.integers(0, max(2, n // 3), size=n)  # many ties, like nearest-neighbour indices
        expected = kendalltau(x, y).statistic
        assert kendall_tau(x, y) == pytest.approx(0.0 if np.isnan(expected) else expected, abs=1e-12)
    assert kendall_tau(np.arange(5), np.zeros(5)) == 0.0, "undefined tau (constant neighbours) counts as 0"
    assert kendall_tau(np.arange(5), np.arange(5)[::-1]) == -1.0


def test_alignment_of_identical_reversed_and_hand_made_sequences():
    line = np.linspace(0, 1, 12)[:, None] * np.ones((1, 3))
    perfect = alignment_scores([line, line + 1e-3, line * 1.01])
    assert perfect == {"kendall_tau": 1.0, "cycle_consistency": 1.0, "num_pairs": 6}
    reversed_scores = alignment_scores([line, line[::-1]])
    assert reversed_scores["kendall_tau"] == -1.0 and reversed_scores["cycle_consistency"] == 1.0
    u = np.array([[0.0], [1.0], [2.0], [3.0]])
    v = np.array([[0.0], [0.1], [3.0]])
    np.testing.assert_array_equal(nearest_neighbours(u, v), [0, 1, 2, 2])
    np.testing.assert_array_equal(nearest_neighbours(v, u), [0, 0, 3])
    scores = alignment_scores([u, v], tolerance=0)
    # u -> v -> u: 0->0->0, 1->1->0 (off by 1), 2->2->3 (off by 1), 3->2->3: 2 of 4 exact
    # v -> u -> v: 0->0->0, 1->0->0 (off by 1), 2->3->2: 2 of 3 exact
    assert scores["cycle_consistency"] == pytest.approx((2 / 4 + 2 / 3) / 2)
    assert alignment_scores([u, v], tolerance=1)["cycle_consistency"] == 1.0
    assert alignment_scores([u])["kendall_tau"] is None
    sub = alignment_scores([line] * 6, max_pairs=7)
    assert sub["num_pairs"] == 7
    # The subset is a seeded random one, not the first pairs: video 0, reversed, is in
    # every one of the first 5 pairs, where each scores tau -1.
    videos = [line[::-1]] + [line] * 5
    firsts = [alignment_scores(videos, max_pairs=5, seed=s)["kendall_tau"] for s in range(4)]
    assert all(tau > -1.0 for tau in firsts) and len(set(firsts)) > 1
    assert alignment_scores(videos, max_pairs=5, seed=2) == alignment_scores(videos, max_pairs=5, seed=2)
    with pytest.raises(ValueError, match="at least 2 frames per video; video 1 has 1"):
        alignment_scores([line, line[::100]])  # a stride as long as the video: cycle consistency 1.0 otherwise


def test_curves_and_progress_correlation():
    np.testing.assert_allclose(resample_curve(np.array([0.0, 1.0]), 5), [0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(resample_curve(np.array([2.0]), 3), [2, 2, 2])
    assert progress_correlation([np.linspace(-1, 0, 20)]) == pytest.approx(1.0)
    assert progress_correlation([np.linspace(-1, 0, 20) ** 2]) < 0
    assert progress_correlation([np.zeros(10)]) == 0.0  # flat: no progress tracked
    assert progress_correlation([np.zeros(2)]) is None  # too short to say
    # One rising curve and one flat one: half as good as rising on both, not as good.
    assert progress_correlation([np.linspace(-1, 0, 20), np.full(20, -0.5)]) == pytest.approx(0.5)
    noise = np.full(20, -0.5, np.float32) + np.random.default_rng(0).normal(0, 1e-7, 20).astype(np.float32)
    assert progress_correlation([noise]) == 0.0


def test_evaluate_writes_metrics_and_plots(trained, demo_dir, failure_dir, tmp_path):
    from reward_models.data import load_dataset

    _, path = trained
    videos = load_dataset(demo_dir)[:5] + load_dataset(failure_dir)
    result = evaluate(path, videos, stride=3, out_dir=tmp_path)
    assert (result.num_success, result.num_failure, result.stride) == (5, 6, 3)
    assert result.num_pairs == 20
    assert set(result.progress_correlation) == {"l2", "squared"}
    assert len(result.reward_curves["success"]["mean"]) == 50
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["metrics.json", "reward_failure.png", "reward_mean.png", "reward_success.png"]
    for png in tmp_path.glob("*.png"):
        data = png.read_bytes()
        assert data[:8] == PNG_SIGNATURE and len(data) > 5000
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["kendall_tau"] == pytest.approx(result.kendall_tau)
    assert saved["reward_curves"]["failure"]["num_episodes"] == 6
    # Again without failures, into the same folder: the first run's failure plot goes.
    evaluate(path, videos[:5], stride=3, out_dir=tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "reward_mean.png", "reward_success.png"]
    # the Python result and a reward built by hand agree
    reward = LearnedReward.load(path)
    first = reward.predict_video(videos[0])
    assert saved["reward_curves"]["success"]["mean"][0] == pytest.approx(
        np.mean([reward.predict_video(v)[0] for v in videos[:5]]), abs=1e-5
    )
    assert np.isfinite(first).all()


def test_evaluate_command_on_the_heldout_split(trained, demo_dir, failure_dir, tmp_path, capsys):
    _, path = trained
    code = main([str(path), "--data", str(demo_dir), "--episodes", str(failure_dir), "--out", str(tmp_path / "e")])
    assert code == 0
    out = capsys.readouterr().out
    assert "4 successful, 6 failed" in out and "Kendall's tau" in out and "cycle consistency" in out
    metrics = json.loads((tmp_path / "e" / "metrics.json").read_text())
    assert metrics["num_pairs"] == 12
    assert (tmp_path / "e" / "reward_failure.png").exists()

    assert main([str(path), "--data", str(failure_dir)]) == 2
    assert "held-out videos are not in this data directory" in capsys.readouterr().err
    assert main([str(path), "--data", str(failure_dir), "--split", "all", "--distance", "squared"]) == 0
    assert "0 successful, 6 failed" in capsys.readouterr().out
    assert main([str(tmp_path / "missing.safetensors"), "--data", str(demo_dir)]) == 2
    assert "no such checkpoint file" in capsys.readouterr().err
    # An --out that cannot be made is refused before anything is evaluated.
    (tmp_path / "a_file").write_text("")
    with pytest.raises(SystemExit) as refused:
        main([str(path), "--data", str(demo_dir), "--out", str(tmp_path / "a_file" / "e")])
    assert refused.value.code == 2 and "a_file is a file, so" in capsys.readouterr().err


def test_evaluate_command_takes_a_shipped_rewards_name(tmp_path, capsys, monkeypatch):
    import dataclasses
    import shutil

    from reward_models.data import save_video
    from reward_models.synthetic import push_videos

    for video in push_videos(3, seed=5):  # synthetic pushes, with xarm_push's node names
        save_video(tmp_path / video.name, dataclasses.replace(video, node_names=("gripper", "cube", "goal")))
    assert main(["xarm_push", "--data", str(tmp_path), "--split", "all", "--stride", "5"]) == 0
    assert "Kendall's tau" in capsys.readouterr().out
    # Any other bare name is a file, if there is one (graphirl-train-reward --output mine writes ./mine).
    from graphirl_envs import pretrained

    shutil.copy(pretrained.resolve("xarm_push"), tmp_path / "mine")
    monkeypatch.chdir(tmp_path)
    assert main(["mine", "--data", ".", "--split", "all", "--stride", "5"]) == 0
    assert "Kendall's tau" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["xarm_nope", "--data", str(tmp_path)])
    assert "no shipped reward named 'xarm_nope' (shipped: " in capsys.readouterr().err


def test_heldout_split_refuses_other_videos_of_the_same_names(trained, demo_dir, tmp_path, capsys):
    # Generated sets reuse names (push_000, ...): by name alone, another set, or the
    # training set itself, would be scored as the held-out videos.
    import dataclasses
    import shutil

    from reward_models.data import load_video, save_video

    _, path = trained
    heldout = LearnedReward.load(path).checkpoint.provenance["data"]["heldout_videos"]
    other = tmp_path / "other"
    shutil.copytree(demo_dir, other)
    video = load_video(other / f"{heldout[1]}.npz")
    shifted = dataclasses.replace(video, boxes=np.clip(video.boxes + 0.01, 0.0, 1.0))
    save_video(other / heldout[1], shifted)
    assert main([str(path), "--data", str(other)]) == 2
    assert f"1 of the checkpoint's 4 held-out videos have other boxes in this data directory than in training " \
           f"(first: '{heldout[1]}')" in capsys.readouterr().err
    assert main([str(path), "--data", str(demo_dir)]) == 0


def test_pair_count_and_stride_below_one_are_refused_before_any_work(trained, demo_dir, capsys):
    _, path = trained
    with pytest.raises(ValueError, match="max_pairs must be >= 1"):
        alignment_scores([np.zeros((3, 2)), np.ones((3, 2))], max_pairs=0)
    with pytest.raises(ValueError, match="stride must be >= 1"):
        evaluate(path, [], stride=0)  # refused before the (empty) videos are looked at
    for flag in ("--max-pairs", "--stride"):
        with pytest.raises(SystemExit):
            main([str(path), "--data", str(demo_dir), flag, "0"])
        assert f"{flag} must be >= 1" in capsys.readouterr().err
    # A stride as long as the videos: an error line naming a video, not a traceback.
    assert main([str(path), "--data", str(demo_dir), "--split", "all", "--stride", "100000"]) == 2
    assert re.search(r"error: evaluate: video \S+ has \d+ frames, and alignment needs 2 \(stride 100000 keeps 1",
                     capsys.readouterr().err)


def test_heldout_split_refuses_a_malformed_record_of_the_heldout_videos():
    from reward_models.data import DataError
    from reward_models.synthetic import push_videos

    videos = push_videos(3, seed=1)
    names = [v.name for v in videos]
    for data, message in [("x", "data record is a str, not a mapping"),
                          ({"heldout_videos": "push_000"}, "heldout_videos is not a list of video names"),
                          ({"heldout_videos": [1, 2]}, "heldout_videos is not a list of video names"),
                          ({"heldout_videos": names, "heldout_digests": ["abc"]}, "one digest per held-out video"),
                          ({}, "records no held-out videos")]:
        with pytest.raises(DataError, match=message):
            heldout_videos({"data": data}, videos, "r.safetensors")
    assert heldout_videos({"data": {"heldout_videos": names[1:]}}, videos, "r.safetensors") == videos[1:]
