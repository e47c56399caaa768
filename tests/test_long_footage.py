"""The long-footage benchmark, short: 200 generated 854x480 frames through segmentation and a few
through the tracker. Memory must not grow with the frames done (masks are streamed to the cache,
never held), and time per frame must not climb. bench/long_footage.py runs the 10,000 frames."""

from capture_project import ensure_registered
from contour_mocap.bench import long_footage


def test_memory_and_time_per_frame_stay_flat_over_the_run(tmp_path):
    ensure_registered()
    lines = []
    figures = long_footage.run(frames=200, track_frames=3, folder=tmp_path, log=lines.append)
    segment = figures["segment"]
    samples = list(segment["rss_mb"].values())
    assert len(samples) == 10
    assert samples[-1] - samples[1] < 40, f"RSS grew over the run: {segment['rss_mb']} MB"
    assert segment["last_ms"] < 3 * segment["first_ms"] + 20, segment
    assert figures["track"]["end"]["frames"] == 3
    assert figures["peak_rss_mb"] < 1536
