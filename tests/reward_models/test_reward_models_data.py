"""The demonstration format: round trips, validation messages, both on-disk layouts."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from reward_models.data import (
    BoxVideo,
    DataError,
    Source,
    load_bbox_txt_split,
    load_dataset,
    load_video,
    save_video,
)

SOURCE = Source(task="push", embodiment="human", domain="real", detector="100doh")


def make_video(frames=5, names=("hand", "cube"), **kwargs) -> BoxVideo:
    rng = np.random.default_rng(0)
    lo = rng.uniform(0.0, 0.5, size=(frames, len(names), 2))
    boxes = np.concatenate([lo, lo + 0.2], axis=-1).astype(np.float32)
    fields = dict(
        boxes=boxes,
        mask=np.ones((frames, len(names)), dtype=bool),
        node_names=names,
        fps=30.0,
        source=SOURCE,
    )
    fields.update(kwargs)
    return BoxVideo(**fields)


def write_raw_npz(path, boxes, mask, metadata):
    np.savez(path, boxes=boxes, mask=mask, metadata=np.array(json.dumps(metadata)))


def good_metadata(**overrides):
    meta = {
        "format": "graphirl-boxes",
        "version": 1,
        "node_names": ["hand", "cube"],
        "fps": 30.0,
        "task": "push",
        "embodiment": "human",
        "domain": "real",
        "detector": "100doh",
        "success": True,
    }
    meta.update(overrides)
    return meta


# --------------------------------------------------------------------------- npz round trip


def test_save_and_load_round_trip(tmp_path):
    video = make_video(mask=np.array([[1, 1], [1, 0], [1, 1], [0, 1], [1, 1]], dtype=bool), success=False,
                       extra={"seed": 7, "camera": "third_person"})
    path = save_video(tmp_path / "sub" / "episode_3", video)
    assert path.name == "episode_3.npz"
    loaded = load_video(path)
    np.testing.assert_array_equal(loaded.boxes, video.boxes)
    np.testing.assert_array_equal(loaded.mask, video.mask)
    assert loaded.boxes.dtype == np.float32 and loaded.mask.dtype == np.bool_
    assert loaded.node_names == ("hand", "cube")
    assert loaded.fps == 30.0
    assert loaded.source == SOURCE
    assert loaded.success is False
    assert loaded.extra == {"seed": 7, "camera": "third_person"}
    assert loaded.name == "episode_3"
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")], "temporary file left behind"


def test_file_is_plain_npz_without_pickle(tmp_path):
    path = save_video(tmp_path / "v.npz", make_video(fps=None))
    with np.load(path, allow_pickle=False) as npz:
        assert sorted(npz.files) == ["boxes", "mask", "metadata"]
        meta = json.loads(str(npz["metadata"]))
    assert meta["format"] == "graphirl-boxes" and meta["version"] == 1
    assert meta["fps"] is None
    assert meta["node_names"] == ["hand", "cube"]
    assert {meta[k] for k in ("task", "embodiment", "domain", "detector")} == {"push", "human", "real", "100doh"}


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(boxes=np.zeros((5, 2, 3), np.float32)), "shape (T, N, 4)"),
        (dict(boxes=np.zeros((0, 2, 4), np.float32), mask=np.zeros((0, 2), bool)), "empty video"),
        (dict(node_names=("hand",)), "node_names has 1"),
        (dict(node_names=("hand", "hand")), "duplicate node names"),
        (dict(node_names=("hand", "")), "non-empty strings"),
        (dict(mask=np.ones((5, 3), bool)), "mask must have shape"),
        (dict(mask=np.full((5, 2), 2)), "mask must be boolean"),
        (dict(fps=-1.0), "fps must be a positive number"),
        (dict(fps=float("nan")), "fps must be a positive number"),
    ],
)
def test_writer_rejects_bad_videos(tmp_path, change, message):
    with pytest.raises(DataError, match=message.replace("(", r"\(").replace(")", r"\)")) as info:
        save_video(tmp_path / "bad.npz", make_video(**change))
    assert "bad.npz" in str(info.value)
    assert not (tmp_path / "bad.npz").exists()


def test_rejects_nan_and_names_frame_and_node(tmp_path):
    video = make_video()
    video.boxes[3, 1, 2] = np.nan
    write_raw_npz(tmp_path / "nan.npz", video.boxes, video.mask, good_metadata())
    with pytest.raises(DataError, match=r"nan\.npz: boxes contain NaN .*frame 3, node 'cube'"):
        load_video(tmp_path / "nan.npz")


def test_rejects_boxes_outside_unit_square(tmp_path):
    video = make_video()
    video.boxes[2, 0, 0] = 1.5
    write_raw_npz(tmp_path / "pixels.npz", video.boxes, video.mask, good_metadata())
    with pytest.raises(DataError, match=r"pixels\.npz: boxes must be normalised to \[0, 1\]; frame 2, node 'hand' has x1 = 1\.5"):
        load_video(tmp_path / "pixels.npz")


def test_accepts_rounding_beyond_unit_square_and_clips_it(tmp_path):
    video = make_video()
    video.boxes[0, 0, 0] = -1e-7
    loaded = load_video(save_video(tmp_path / "v", video))
    assert loaded.boxes[0, 0, 0] == 0.0


def test_rejects_inverted_visible_box_but_not_invisible_one(tmp_path):
    video = make_video()
    for inverted in ([0.5, 0.5, 0.4, 0.6], [0.4, 0.6, 0.5, 0.5]):  # in x, in y
        video.boxes[1, 0] = inverted
        with pytest.raises(DataError, match=r"x2 < x1 or y2 < y1"):
            save_video(tmp_path / "inv", video)
    video.mask[1, 0] = False
    save_video(tmp_path / "inv", video)


@pytest.mark.parametrize(
    "meta, message",
    [
        (good_metadata(format="other"), "expected 'graphirl-boxes'"),
        (good_metadata(version=2), "format version 2 is not supported"),
        ({k: v for k, v in good_metadata().items() if k != "detector"}, r"lacks keys \['detector'\]"),
        ({k: v for k, v in good_metadata().items() if k != "success"}, r"lacks keys \['success'\]"),
        (good_metadata(node_names=["hand", "robot"]), None),
    ],
)
def test_loader_checks_metadata(tmp_path, meta, message):
    video = make_video()
    write_raw_npz(tmp_path / "m.npz", video.boxes, video.mask, meta)
    if message is None:
        assert load_video(tmp_path / "m.npz").node_names == ("hand", "robot")
        return
    with pytest.raises(DataError, match=message) as info:
        load_video(tmp_path / "m.npz")
    assert "m.npz" in str(info.value)


def test_loader_rejects_missing_arrays_bad_json_truncation_and_pickles(tmp_path):
    video = make_video()
    np.savez(tmp_path / "nomask.npz", boxes=video.boxes, metadata=np.array("{}"))
    with pytest.raises(DataError, match=r"nomask\.npz: missing arrays \['mask'\]"):
        load_video(tmp_path / "nomask.npz")

    np.savez(tmp_path / "json.npz", boxes=video.boxes, mask=video.mask, metadata=np.array("{not json"))
    with pytest.raises(DataError, match=r"json\.npz: 'metadata' is not valid JSON"):
        load_video(tmp_path / "json.npz")

    good = save_video(tmp_path / "good", video).read_bytes()
    (tmp_path / "cut.npz").write_bytes(good[: len(good) // 2])
    with pytest.raises(DataError, match=r"cut\.npz: not a readable \.npz file"):
        load_video(tmp_path / "cut.npz")

    np.savez(tmp_path / "obj.npz", boxes=np.array([{"evil": 1}], dtype=object), mask=video.mask,
             metadata=np.array("{}"))
    with pytest.raises(DataError, match=r"obj\.npz: 'boxes' must be a numeric .* dtype object"):  # from its header
        load_video(tmp_path / "obj.npz")

    with pytest.raises(DataError, match=r"absent\.npz: no such file"):
        load_video(tmp_path / "absent.npz")

    import pickle

    (tmp_path / "text.npz").write_text("gripper 0 0 1 1\n")
    (tmp_path / "pickle.npz").write_bytes(pickle.dumps({"boxes": 1}))
    np.save(tmp_path / "array.npy", video.boxes)
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    for name in ("text", "pickle", "array"):  # never "pickled data", which np.load says of any non-archive
        with pytest.raises(DataError, match=rf"{name}\.npz: not an \.npz archive .* its first bytes are"):
            load_video(tmp_path / f"{name}.npz")


def test_npz_is_a_zip_of_plain_arrays(tmp_path):
    path = save_video(tmp_path / "v", make_video())
    with zipfile.ZipFile(path) as archive:
        assert sorted(archive.namelist()) == ["boxes.npy", "mask.npy", "metadata.npy"]


# --------------------------------------------------------------------------- data sets


def test_dataset_is_recursive_and_aligns_node_order(tmp_path):
    first = make_video(names=("hand", "cube"))
    save_video(tmp_path / "a" / "v0", first)
    swapped = make_video(names=("cube", "hand"))
    save_video(tmp_path / "b" / "v1", swapped)
    videos = load_dataset(tmp_path)
    assert [v.name for v in videos] == ["a/v0", "b/v1"]
    assert all(v.node_names == ("hand", "cube") for v in videos)
    np.testing.assert_array_equal(videos[1].boxes[:, 0], swapped.boxes[:, 1])
    np.testing.assert_array_equal(videos[1].boxes[:, 1], swapped.boxes[:, 0])

    ordered = load_dataset(tmp_path, node_names=["cube", "hand"])
    np.testing.assert_array_equal(ordered[1].boxes, swapped.boxes)


def test_dataset_rejects_mismatched_and_unknown_node_names(tmp_path):
    save_video(tmp_path / "v0", make_video(names=("hand", "cube")))
    save_video(tmp_path / "v1", make_video(names=("hand", "peg")))
    with pytest.raises(DataError, match=r"mismatched data set: .*'v1'.*unknown node names \['peg'\].*first video 'v0'"):
        load_dataset(tmp_path)
    with pytest.raises(DataError, match=r"unknown node names \['cube'\]"):
        load_dataset(tmp_path, node_names=["hand", "peg"])


def test_dataset_skips_the_temporary_file_of_a_killed_write(tmp_path):
    save_video(tmp_path / "v0", make_video())
    (tmp_path / ".v1.k2j4x9.npz").write_bytes(b"PK\x03\x04 half a zip")  # left by a write killed mid-way
    (tmp_path / ".partial").mkdir()
    (tmp_path / ".partial" / "v2.npz").write_bytes(b"")
    assert [v.name for v in load_dataset(tmp_path)] == ["v0"]


def test_video_with_no_visible_node_is_refused(tmp_path):
    video = make_video()
    with pytest.raises(DataError, match="no node is visible in any of its 5 frames"):
        save_video(tmp_path / "blind", BoxVideo(video.boxes, np.zeros_like(video.mask), video.node_names, 30.0, SOURCE))


def test_empty_dataset_and_embodiment_filters(tmp_path):
    with pytest.raises(DataError, match="empty data set"):
        load_dataset(tmp_path)
    with pytest.raises(DataError, match="no such data directory"):
        load_dataset(tmp_path / "nope")
    save_video(tmp_path / "h", make_video())
    save_video(tmp_path / "r", make_video(source=Source("push", "robot", "sim", "projection")))
    assert [v.name for v in load_dataset(tmp_path, embodiments=["robot"])] == ["r"]
    assert [v.name for v in load_dataset(tmp_path, exclude_embodiments=["robot"])] == ["h"]
    assert [v.name for v in load_dataset(tmp_path, exclude_embodiments=["Robot"])] == ["h"]
    # A misspelt exclusion would train on the embodiment it meant to hold out.
    for option in ("embodiments", "exclude_embodiments"):
        with pytest.raises(DataError, match=rf"{option} \['robto'\] match no video; its embodiments are \['human', 'robot'\]"):
            load_dataset(tmp_path, **{option: ["robto"]})
    with pytest.raises(DataError, match="after the embodiment filter"):
        load_dataset(tmp_path, exclude_embodiments=["robot", "human"])
    # A held-out set may hold other embodiments than the filter names (checked on the training set).
    assert len(load_dataset(tmp_path, exclude_embodiments=["gripper"], require_filter_matches=False)) == 2
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="empty data set"):
        load_dataset(tmp_path / "empty", exclude_embodiments=["robot"])


# --------------------------------------------------------------------------- authors' layout


def write_txt_video(root, split, cls, video, frames):
    folder = root / split / "bboxes" / cls / video
    folder.mkdir(parents=True)
    for index, lines in enumerate(frames):
        (folder / f"{index:06d}.txt").write_text("".join(line + "\n" for line in lines))
    return folder


def test_reads_the_authors_bbox_layout(tmp_path):
    frames = [[f"hand 0.1 0.2 0.3 0.{4 + (i % 5)}", "cube 0.5 0.5 0.6 0.6"] for i in range(12)]
    frames[3] = ["cube 0.5 0.5 0.6 0.6"]  # hand not detected
    write_txt_video(tmp_path, "train", "gripper", "0", frames)
    write_txt_video(tmp_path, "train", "longstick", "7", [["cube 0.4 0.4 0.5 0.5", "hand 0 0 1 1"]] * 3)
    videos = load_bbox_txt_split(tmp_path / "train", task="sweep", fps=10.0)
    assert [v.name for v in videos] == ["gripper/0", "longstick/7"]
    first = videos[0]
    assert first.node_names == ("hand", "cube")
    assert first.source.embodiment == "gripper" and first.source.task == "sweep" and first.fps == 10.0
    assert first.num_frames == 12
    assert not first.mask[3, 0] and first.mask[3, 1] and first.mask[[0, 1, 2, 4]].all()
    # frames are ordered by number: 000010 comes after 000009
    np.testing.assert_allclose(first.boxes[10, 0], [0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(first.boxes[9, 0], [0.1, 0.2, 0.3, 0.8])
    second = load_dataset(tmp_path / "train")[1]
    assert second.node_names == ("hand", "cube"), "load_dataset aligns to the first video's node order"
    np.testing.assert_allclose(second.boxes[0], [[0, 0, 1, 1], [0.4, 0.4, 0.5, 0.5]])


def test_missing_frame_numbers_are_frames_with_nothing_detected(tmp_path):
    folder = write_txt_video(tmp_path, "train", "gripper", "v", [["hand 0.1 0.1 0.2 0.2"]] * 3)
    (folder / "000002.txt").rename(folder / "000005.txt")  # frames 0, 1, 5
    video = load_bbox_txt_split(tmp_path / "train")[0]
    assert video.num_frames == 6, "time is kept: frames 2 to 4 are there, with nothing visible"
    assert video.mask[:, 0].tolist() == [True, True, False, False, False, True]
    (folder / "5.txt").write_text("hand 0.1 0.1 0.2 0.2\n")
    with pytest.raises(DataError, match="a second file for frame 5"):
        load_bbox_txt_split(tmp_path / "train")


@pytest.mark.parametrize(
    "lines, message",
    [
        (["hand 0.1 0.2 0.3"], r"000000\.txt:1: expected 'label x1 y1 x2 y2'"),
        (["hand 0.1 0.2 0.3 high"], r"000000\.txt:1: coordinates are not numbers"),
        (["hand 0.1 0.2 0.3 0.4", "hand 0.1 0.2 0.3 0.4"], r"000000\.txt:2: label 'hand' appears twice"),
        (["hand 10 20 30 40"], r"000000\.txt:1: coordinates must be normalised to \[0, 1\], got 'hand 10 20 30 40'"),
        (["cup 0.1 0.1 0.2 0.2", "hand 0.5 0.2 0.3 0.4"], r"000000\.txt:2: box has x2 < x1 or y2 < y1"),
        (["hand 0.2 0.5 0.3 0.4"], r"000000\.txt:1: box has x2 < x1 or y2 < y1"),
        (["hand nan 0.2 0.3 0.4"], r"000000\.txt:1: coordinates must be normalised"),
    ],
)
def test_bbox_layout_errors_name_file_and_line(tmp_path, lines, message):
    write_txt_video(tmp_path, "valid", "gripper", "v", [lines])
    with pytest.raises(DataError, match=message):
        load_dataset(tmp_path / "valid")


def test_bbox_layout_takes_boxes_equal_in_float32_or_within_the_tolerance(tmp_path):
    write_txt_video(tmp_path, "valid", "gripper", "v", [["hand 0.30000001 0.2 0.3 0.4", "cup 1.0000005 0.1 1.0 0.2"]])
    (video,) = load_dataset(tmp_path / "valid")
    np.testing.assert_allclose(video.boxes[0], [[0.3, 0.2, 0.3, 0.4], [1.0, 0.1, 1.0, 0.2]], atol=1e-6)


def test_bbox_layout_structural_errors(tmp_path):
    with pytest.raises(DataError, match="no 'bboxes' folder"):
        load_bbox_txt_split(tmp_path)
    (tmp_path / "s" / "bboxes" / "gripper" / "v").mkdir(parents=True)
    with pytest.raises(DataError, match=r"gripper/v: empty video"):
        load_dataset(tmp_path / "s")
    (tmp_path / "s" / "bboxes" / "gripper" / "v" / "frame.txt").write_text("hand 0 0 1 1\n")
    with pytest.raises(DataError, match="frame file names must be frame numbers"):
        load_dataset(tmp_path / "s")
    (tmp_path / "s" / "bboxes" / "gripper" / "v" / "frame.txt").rename(tmp_path / "s" / "bboxes" / "gripper" / "v" / "000000.txt")
    with pytest.raises(DataError, match="unknown node names"):
        load_bbox_txt_split(tmp_path / "s", node_names=["cube"])


def test_bbox_layout_nodes_are_every_label_of_the_split(tmp_path):
    write_txt_video(tmp_path, "train", "gripper", "0", [["hand 0.1 0.1 0.2 0.2", "cube 0.5 0.5 0.6 0.6"]] * 3)
    write_txt_video(tmp_path, "train", "gripper", "1", [["hand 0.1 0.1 0.2 0.2"]] * 3)  # the cube never seen
    write_txt_video(tmp_path, "train", "gripper", "2", [["goal 0.7 0.7 0.8 0.8", "hand 0 0 0.1 0.1"]] * 2)
    videos = load_dataset(tmp_path / "train")
    assert [v.node_names for v in videos] == [("hand", "cube", "goal")] * 3
    assert videos[1].mask.tolist() == [[True, False, False]] * 3
    np.testing.assert_allclose(videos[2].boxes[0, 2], [0.7, 0.7, 0.8, 0.8])


def test_bbox_layout_unreadable_and_odd_frame_files(tmp_path):
    folder = write_txt_video(tmp_path, "s", "gripper", "v", [["hand 0 0 1 1"]] * 2)
    (folder / "000001.txt").write_bytes(b"hand 0 0 1 1\n\xff\xfe\n")
    with pytest.raises(DataError, match=r"000001\.txt: cannot read this frame file \(UnicodeDecodeError"):
        load_dataset(tmp_path / "s")
    (folder / "000001.txt").write_text("hand 0 0 1 1\n")
    (folder / "000002.txt").mkdir()  # a folder with a frame's name is not a frame
    assert load_dataset(tmp_path / "s")[0].num_frames == 2
    (folder / "\u00b2.txt").write_text("hand 0 0 1 1\n")  # a digit to isdigit(), not to int()
    with pytest.raises(DataError, match="frame file names must be frame numbers"):
        load_dataset(tmp_path / "s")
    (folder / "\u00b2.txt").unlink()
    (folder / "000999999.txt").write_text("hand 0 0 1 1\n")  # a mistyped frame number
    with pytest.raises(DataError, match=r"frame numbers 0 to 999999 but only 3 frame files"):
        load_dataset(tmp_path / "s")


def test_hostile_metadata_values_are_data_errors(tmp_path):
    path = tmp_path / "v.npz"
    boxes, mask = np.full((2, 2, 4), 0.5, np.float32), np.ones((2, 2), bool)
    write_raw_npz(path, boxes, mask, good_metadata(fps=10**400))
    with pytest.raises(DataError, match="fps must be a positive number"):
        load_video(path)
    write_raw_npz(path, boxes, mask, good_metadata(fps="25"))
    with pytest.raises(DataError, match="fps must be a positive number or None, got '25'"):  # a string, shown as one
        load_video(path)
    np.savez(path, boxes=boxes, mask=mask, metadata=np.array('{"a": ' + "[" * 100_000 + "]" * 100_000 + "}"))
    with pytest.raises(DataError, match="not valid JSON"):
        load_video(path)


def test_data_sets_are_read_through_symlinked_folders(tmp_path):
    import os

    save_video(tmp_path / "elsewhere" / "linked", make_video())
    save_video(tmp_path / "set" / "own", make_video())
    os.symlink(tmp_path / "elsewhere", tmp_path / "set" / "more")
    os.symlink(tmp_path / "set", tmp_path / "set" / "loop")  # a cycle is walked once
    assert [v.name for v in load_dataset(tmp_path / "set")] == ["more/linked", "own"]
