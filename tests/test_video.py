"""The mp4 helper every video goes through: H.264 that browsers play, read back with
PyAV (codec, pixel format, frame count, size, colours); demonstration sets' mp4v."""

import av
import cv2
import numpy as np
import pytest

from graphirl_envs.video import Mp4Writer, h264_encoder, write_mp4


def read_back(path):
    """(codec name, pixel format, RGB frames) of the file's video stream, by PyAV."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = [frame.to_ndarray(format="rgb24") for frame in container.decode(stream)]
        return stream.codec_context.name, stream.codec_context.pix_fmt, frames


def red_and_blue(height, width):
    red = np.zeros((height, width, 3), np.uint8)
    red[..., 0] = 220
    blue = np.zeros_like(red)
    blue[..., 2] = 220
    return red, blue


def test_h264_encoding_is_in_the_wheel():
    assert h264_encoder() in ("libx264", "libopenh264")


@pytest.mark.parametrize("size", [(48, 64), (47, 63)], ids=["even", "odd"])
def test_videos_are_h264_yuv420p_with_every_frame(tmp_path, size):
    red, blue = red_and_blue(*size)
    path = tmp_path / "sub" / "clip.mp4"  # missing folders are made
    write_mp4(path, [red] * 7 + [blue] * 6, fps=25)
    codec, pixel_format, frames = read_back(path)
    assert (codec, pixel_format) == ("h264", "yuv420p")
    assert len(frames) == 13
    # Odd sides are made even (yuv420p): one row and column more, a copy of the last.
    assert frames[0].shape == (size[0] + size[0] % 2, size[1] + size[1] % 2, 3)
    assert frames[0][..., 0].mean() > 180 and frames[0][..., 2].mean() < 40  # red stays red
    assert frames[-1][..., 2].mean() > 180 and frames[-1][..., 0].mean() < 40
    with av.open(str(path)) as container:
        assert float(container.streams.video[0].average_rate) == 25
    data = path.read_bytes()
    assert data.index(b"moov") < data.index(b"mdat")  # faststart: players start before the whole file is in


def test_demonstration_sets_keep_mp4v(tmp_path):
    red, blue = red_and_blue(48, 64)
    write_mp4(tmp_path / "demo.mp4", [red] * 3 + [blue] * 3, fps=25, codec="mp4v")
    codec, _, frames = read_back(tmp_path / "demo.mp4")
    assert codec == "mpeg4" and len(frames) == 6
    capture = cv2.VideoCapture(str(tmp_path / "demo.mp4"))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 6


def test_nothing_is_written_without_a_frame(tmp_path):
    with Mp4Writer(tmp_path / "empty.mp4", fps=25):
        pass
    assert not (tmp_path / "empty.mp4").exists()


def test_bad_frames_and_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="codec must be one of"):
        Mp4Writer(tmp_path / "x.mp4", 25, codec="hevc")
    with pytest.raises(ValueError, match="fps must be"):
        Mp4Writer(tmp_path / "x.mp4", 0)
    with Mp4Writer(tmp_path / "x.mp4", 25) as video:
        with pytest.raises(ValueError, match=r"uint8 RGB \(H, W, 3\), got float64"):
            video.write(np.zeros((8, 8, 3)))
        video.write(np.zeros((8, 8, 3), np.uint8))
        with pytest.raises(ValueError, match=r"frame of size \(10, 8\) after frames of \(8, 8\)"):
            video.write(np.zeros((10, 8, 3), np.uint8))
    assert len(read_back(tmp_path / "x.mp4")[2]) == 1
