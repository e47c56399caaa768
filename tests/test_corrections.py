"""bench.corrections' simulated artist: which joints a corrected frame gets, on which frames, and
the pins reaching the tracker from clip tracks on any frame (one track per bone end)."""

import numpy as np

from contour_mocap.bench.corrections import evenly, pin_targets

# DAVIS (BADJA) joints on the default dog's bones, as bench/correspondences gives them
TARGETS = {"upper_left_1": ("lhumerus", "tail"), "upper_left_2": ("lradius", "tail"),
           "upper_left_3": ("lforepaw", "tail"), "upper_right_3": ("rforepaw", "tail"),
           "lower_left_1": ("lfemur", "tail"), "lower_left_3": ("lhindpaw", "tail"),
           "lower_right_3": ("rhindpaw", "tail"), "nose": ("snout", "tail")}


def test_frames_spread_evenly_over_the_annotated_ones():
    annotated = [8, 13, 18, 19, 24, 29, 34, 40, 45, 50, 55]      # DAVIS dog's BADJA frames after the fit
    assert evenly(annotated, 1) == [29]
    assert evenly(annotated, 2) == [18, 45]
    assert evenly(annotated, 4) == [13, 24, 34, 50]
    assert evenly(annotated, 20) == annotated


def test_paws_pins_and_their_markers_on_two_frames_reach_the_tracker(blender, tmp_path):
    import cv2

    from contour_mocap.bench.long_footage import default_dog_model
    from contour_mocap.bench.pipeline import pin_tracks
    from contour_mocap.operators.tracking import pins_from_tracks

    model = default_dog_model()
    scored = set(TARGETS) - {"lower_left_1"}
    paws = pin_targets(TARGETS, scored, model, "paws")
    assert set(paws) == {"upper_left_3", "upper_right_3", "lower_left_3", "lower_right_3"}
    legs = pin_targets(TARGETS, scored, model, "legs")
    assert set(legs) == set(scored) - {"nose"}          # a leg's unscored joint is not pinned either
    assert set(pin_targets(TARGETS, scored, model, "all")) == scored

    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(8):
        cv2.imwrite(str(folder / f"{i:04d}.png"), np.full((180, 320, 3), 90, np.uint8))
    clip = blender.data.movieclips.load(str(folder / "0000.png"))
    pixels = {2: np.array([[40.0, 150.0], [60.0, 152.0], [200.0, 149.0], [220.0, 151.0]]),
              6: np.array([[50.0, 140.0], [70.0, 141.0], [210.0, 142.0], [230.0, 139.0]])}
    visible = np.array([True, True, True, False])
    for frame, xy in pixels.items():
        pin_tracks(clip, frame, paws, xy, visible)
    pinned = [f"{bone} tail" for (bone, _), shown in zip(paws.values(), visible) if shown]
    assert sorted(t.name for t in clip.tracking.tracks) == sorted(pinned)     # one track per bone end
    for frame, xy in pixels.items():
        pins = pins_from_tracks(clip, frame, model.skeleton)
        found = {(model.skeleton.names[p.bone], p.end): (p.x, p.y) for p in pins}
        expected = {(bone, end): tuple(xy[k]) for k, (bone, end) in enumerate(paws.values()) if visible[k]}
        assert found.keys() == expected.keys()
        for key, point in expected.items():
            assert np.allclose(found[key], point, atol=0.01)
    assert pins_from_tracks(clip, 4, model.skeleton) == []
