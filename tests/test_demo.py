"""`make demo` end to end at a reduced length: the sample is rendered, segmented, fitted and
tracked, every output is written, and the metrics against the known motion clear a floor."""

import json
import subprocess
import sys

import cv2

from conftest import REPO


def test_demo_runs_end_to_end(tmp_path):
    out = tmp_path / "demo_out"
    command = [sys.executable, str(REPO / "tools" / "demo.py"), "--frames", "16", "--size", "320x180",
               "--camera", "known", "--solver", "silhouette", "--out", str(out)]
    finished = subprocess.run(command, capture_output=True, text=True, timeout=1500)
    assert finished.returncode == 0, finished.stderr[-3000:]
    for name in ("demo.blend", "overlay.mp4", "contact_sheet.png", "metrics.json"):
        assert (out / name).is_file(), name
    video = cv2.VideoCapture(str(out / "overlay.mp4"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == 16
    report = json.loads((out / "metrics.json").read_text())
    print(json.dumps(report, indent=1))
    assert report["frames"] == 16
    assert report["segmentation"]["iou_mean"] > 0.6
    assert report["tracking"]["silhouette_iou_mean"] > 0.4
    assert report["tracking"]["pck_0.2"] > 0.4
    assert "Metrics against the known motion" in finished.stdout
