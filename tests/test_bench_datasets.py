"""Benchmark datasets follow the contract: DAVIS+BADJA read in place, and a rendered glTF rig
whose ground-truth joints, projected through the real Blender camera, land on its rendered
ground-truth mask (camera conventions checked end to end)."""

import argparse

import numpy as np
import pytest

from contour_mocap.bench.datasets import badja, davis, demo, gltf
from contour_mocap.bench.datasets.contract import Dataset
from contour_mocap.bench.datasets.joint_targets import joint_targets, scored_joints
from contour_mocap.bench import run_all, seeds
from contour_mocap.core.segment import SegmentSettings
from contour_mocap.bench.run import add_arguments, score
from contour_mocap.core import metrics

from conftest import DATA, data_path


def joints_in_masks(dataset):
    """(hits, visible count): visible annotated joints that fall on their frame's mask."""
    pixels, visible = dataset.joints_2d()
    hits = total = 0
    for f in range(len(dataset)):
        chosen = visible[f] & np.all(np.isfinite(pixels[f]), axis=1)
        if not chosen.any():
            continue
        mask = dataset.read_mask(f)
        xy = np.floor(pixels[f][chosen]).astype(int)
        h, w = mask.shape
        inside = (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)
        hits += int(mask[xy[inside, 1], xy[inside, 0]].sum())
        total += int(chosen.sum())
    return hits, total


@pytest.mark.parametrize("sequence, frames, annotated", [("dog", 60, 12), ("dog-agility", 25, 5)])
def test_davis_dataset_frames_and_badja_joints_on_masks(tmp_path, sequence, frames, annotated):
    data_path("davis2016_480p", "JPEGImages", "480p", sequence)
    dataset = Dataset.open(davis.build(sequence, tmp_path / sequence, DATA))
    assert len(dataset) == frames and dataset.size == (854, 480)
    assert len(dataset.meta["joints"]["annotated"]) == annotated
    assert dataset.joint_names == list(badja.JOINTS.values())
    assert dataset.read_image(0).shape == (480, 854, 3)
    hits, total = joints_in_masks(dataset)
    assert total >= 5 * annotated
    assert hits >= 0.9 * total
    first = dataset.initial_frame
    assert first in dataset.meta["joints"]["annotated"]
    # the declared camera sees the subject frame's origin in front of it, inside the image
    camera = dataset.cameras()[first]
    origin = dataset.subject_frame().origin[None]
    assert camera.depth(origin)[0] > 0
    u, v = camera.project(origin)[0]
    assert 0 <= u < 854 and 0 <= v < 480


def test_davis_joints_map_onto_every_reference_rig(tmp_path):
    dataset = Dataset.open(davis.build("dog", tmp_path / "dog", DATA))
    for rig in ("default_dog", "Husky.glb", "Fox.glb"):
        targets = joint_targets(dataset, rig)
        assert set(targets) <= set(dataset.joint_names) and len(targets) >= 12
        assert all(end in ("head", "tail") for _, end in targets.values())


def test_gltf_fox_render_masks_and_projected_joints(blender, tmp_path):
    glb = data_path("gltf_fox_khronos", "Fox.glb")
    dataset = Dataset.open(gltf.build(glb, "Walk", tmp_path / "fox", frames=6, width=320, height=180))
    assert len(dataset) == 6 and dataset.size == (320, 180)
    for f in range(6):
        mask = dataset.read_mask(f)
        assert mask.shape == (180, 320) and 0.02 < mask.mean() < 0.6
        image = dataset.read_image(f)
        assert image.shape == (180, 320, 3)
    cameras = dataset.cameras()
    assert not np.allclose(cameras[0].camera_to_world, cameras[-1].camera_to_world)  # it moves
    hits, total = joints_in_masks(dataset)
    assert total >= 6 * 15
    assert hits >= 0.9 * total
    # the stored 2D joints are the 3D ones through the stored cameras
    pixels, _ = dataset.joints_2d()
    world = dataset.joints_3d()
    assert np.allclose(cameras[3].project(world[3]), pixels[3], atol=1e-6)
    names, angles = dataset.angles()
    assert angles.shape == (6, len(names)) and np.isfinite(angles).mean() > 0.7
    # joint targets for the same rig are its own bones
    targets = joint_targets(dataset, str(glb))
    assert targets["b_Head_05:head"] == ("b_Head_05", "head")
    # scored against itself, the ground truth has no angle error; a 10-degree bias has 10
    result = ground_truth_result(dataset, list(range(6)))
    assert score(dataset, result, str(glb))["tracking"]["angle_error_deg"] == pytest.approx(0.0, abs=1e-9)
    result["angles"] = {bone: a + np.radians(10.0) for bone, a in result["angles"].items()}
    assert score(dataset, result, str(glb))["tracking"]["angle_error_deg"] == pytest.approx(10.0)


def test_demo_dog_walks_then_sits_on_its_masks(blender, tmp_path):
    dataset = Dataset.open(demo.build(tmp_path / "demo", frames=10, width=320, height=180))
    assert len(dataset) == 10
    hits, total = joints_in_masks(dataset)
    assert total >= 10 * 30 and hits >= 0.85 * total
    world = dataset.joints_3d()
    frame = dataset.subject_frame()
    local = frame.to_local(world.reshape(-1, 3)).reshape(world.shape)
    centre = local.mean(axis=1)
    assert centre[4, 0] > centre[0, 0] + 0.1        # it walks forward along the subject x
    assert centre[-1, 1] < centre[0, 1] - 0.05      # and ends lower, seated
    names, angles = dataset.angles()
    assert "lfemur" in names and np.isfinite(angles[:, names.index("lfemur")]).all()
    # another rig is scored on the dog's BADJA points: the Husky's counterparts, named as in BADJA
    husky = data_path("quaternius_animated_animals", "Husky.glb")
    badja_names = set(dataset.meta["joints"]["sets"]["badja"])
    assert set(scored_joints(dataset, str(husky))) == badja_names and len(badja_names) == 18
    assert joint_targets(dataset, str(husky))["upper_right_1"] == ("FrontLowerLeg.R", "head")
    assert set(joint_targets(dataset, "default_dog")) == set(dataset.meta["joints"]["sets"]["rig"])
    result = ground_truth_result(dataset, list(range(10)), shift=0.15)
    for name in dataset.meta["joints"]["sets"]["rig"]:
        result["joints_2d"][name][:] = np.nan   # the Husky has none of the dog's own joints
    scores = score(dataset, result, str(husky))
    assert scores["tracking"]["pck_0.2"] == 1.0 and scores["tracking"]["pck_0.1"] == 0.0
    assert scores["tracking"]["angle_error_deg"] is None and 0 < scores["tracking"]["pck_joints"] <= 18 * 9


def ground_truth_result(dataset, frames, shift=0.0):
    """What a perfect pipeline would return (joints moved right by `shift` x the PCK unit)."""
    pixels, _ = dataset.joints_2d()
    masks = [dataset.read_mask(i) for i in frames]
    scales = np.array([metrics.pck_scale(m) for m in masks])
    joints = {name: pixels[frames, j] + np.outer(shift * scales, [1.0, 0.0])
              for j, name in enumerate(dataset.joint_names)}
    result = {"frames": frames, "segmentation_masks": list(masks), "model_masks": list(masks), "joints_2d": joints,
              "timings": {"segmentation_seconds": 2.0, "tracking_seconds": 1.0}}
    angles = dataset.angles()
    if angles is not None:
        result["angles"] = {bone: angles[1][frames, b] for b, bone in enumerate(angles[0])}
    return result


def test_scores_of_the_ground_truth_and_of_shifted_joints(tmp_path):
    dataset = Dataset.open(davis.build("dog-agility", tmp_path / "agility", DATA))
    frames = list(range(len(dataset)))
    perfect = score(dataset, ground_truth_result(dataset, frames), "default_dog")
    assert perfect["segmentation"]["iou_mean"] == 1.0 and perfect["tracking"]["silhouette_iou_mean"] == 1.0
    assert perfect["tracking"]["pck_0.1"] == 1.0 and perfect["tracking"]["pck_0.2"] == 1.0
    assert perfect["segmentation"]["fps"] == len(frames) / 2.0
    assert perfect["tracking"]["fps"] == (len(frames) - 1) / 1.0       # the frames after the initial one
    assert perfect["tracking"]["angle_error_deg"] is None               # DAVIS has no angles
    # 15 % of the PCK unit away: outside 0.1, inside 0.2
    shifted = score(dataset, ground_truth_result(dataset, frames, shift=0.15), "default_dog")
    assert shifted["tracking"]["pck_0.1"] == 0.0 and shifted["tracking"]["pck_0.2"] == 1.0
    # the initial frame (0, annotated) is not scored: 4 later annotated frames remain
    counted = shifted["tracking"]["pck_joints"]
    _, visible = dataset.joints_2d()
    assert counted == int(visible[1:].sum())


def test_run_all_rewrites_only_its_results_section(tmp_path):
    doc = tmp_path / "benchmarks.md"
    doc.write_text(f"# Benchmarks\nintro\n{run_all.BEGIN}\nold table\n{run_all.END}\nafter\n")
    results = [{"dataset": "davis:dog", "solver": None, "frames": 60,
                "segmentation": {"iou_mean": 0.91234, "fps": 20.0},
                "tracking": {"silhouette_iou_mean": 0.8, "pck_0.1": 0.5, "pck_0.2": 0.75,
                             "angle_error_deg": None, "fps": 30.5},
                "total_seconds": 12.25, "peak_rss_mb": 512.0},
               {"dataset": "demo", "solver": None, "error": "bench: error: no pipeline"}]
    run_all.write_doc(run_all.results_section(results, [["tools/contour-mocap", "bench", "--dataset", "demo"]]), doc)
    text = doc.read_text()
    assert text.startswith("# Benchmarks\nintro\n") and text.endswith("after\n") and "old table" not in text
    assert "| davis:dog | - | 60 | 0.912 | 20.0 | 0.800 | 0.500 | 0.750 | - | 30.5 | 12.2 | 512.0 |" in text
    assert "| demo | - | failed: bench: error: no pipeline |" in text
    assert "nproc" in text and "tools/contour-mocap bench --dataset demo" in text


def test_run_all_segments_the_horses_also_at_the_finer_scale():
    """The thin-legged clips get a row segmented at FINE_SCALE, through bench.run's own option."""
    horse = dict(run_all.variants("gltf:Horse.glb:Walk"))
    assert horse["silhouette, segmentation at 0.5"] == ["--solver", "silhouette", "--seg-scale", "0.5"]
    assert not any("segmentation at" in label for label, _ in run_all.variants("gltf:Fox.glb:Walk"))
    assert dict(run_all.variants("davis:dog"))["silhouette, true masks"][-1] == "--true-masks"
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--dataset", "gltf:Horse.glb:Walk", "--out", "x.json",
                              *horse["silhouette, segmentation at 0.5"]])
    assert args.seg_scale == 0.5 and parser.parse_args(["--dataset", "demo", "--out", "x.json"]).seg_scale is None


def test_seeds_table_gives_each_score_s_mean_and_range_and_counts_failures():
    """bench.seeds runs bench.run once per Segment Subject seed, the default first, through
    bench.run's --seg-seed; its table gives mean (min-max) per score and leaves failed runs out."""
    assert seeds.seeds(3) == [SegmentSettings().seed, 1, 2]
    args = argparse.ArgumentParser()
    add_arguments(args)
    assert args.parse_args(["--dataset", "demo", "--out", "x.json", "--seg-seed", "2"]).seg_seed == 2
    assert args.parse_args(["--dataset", "demo", "--out", "x.json", "--seg-band", "8"]).seg_band == 8.0
    run = {"segmentation": {"iou_mean": 0.9}, "tracking": {"silhouette_iou_mean": 0.8, "pck_0.1": 0.75,
                                                            "pck_0.2": 0.9, "fps": 10.0}}
    other = {"segmentation": {"iou_mean": 0.8}, "tracking": {"silhouette_iou_mean": 0.6, "pck_0.1": 0.25,
                                                              "pck_0.2": 0.5, "fps": 20.0}}
    lines = seeds.table({"demo": [run, other, {"dataset": "demo", "error": "bench: error: boom"}]})
    assert lines[2] == ("| demo | 2 (1 failed: bench: error: boom) | 0.850 (0.800-0.900) | 0.700 (0.600-0.800) "
                        "| 0.500 (0.250-0.750) | 0.700 (0.500-0.900) | 15.000 (10.000-20.000) |")


def test_segmentation_is_scored_apart_from_its_key_frames(tmp_path):
    dataset = Dataset.open(davis.build("dog", tmp_path / "dog", DATA))
    assert dataset.initial_frame == 3                     # the first BADJA frame
    frames = list(range(len(dataset)))
    result = ground_truth_result(dataset, frames)
    result["segmentation_keys"] = [0]                     # segmented from the frame-0 mask
    result["segmentation_masks"][1] = np.zeros_like(result["segmentation_masks"][1])
    result["model_masks"][2] = None                       # before the initial fit: not scored
    scores = score(dataset, result, "default_dog")
    assert scores["segmentation"]["iou_mean"] == pytest.approx(58 / 59)
    assert scores["tracking"]["silhouette_iou_mean"] == 1.0
    assert scores["tracking"]["fps"] == len(frames) - 4   # frames 4..59 in one second


def test_davis_subject_frame_faces_the_way_the_dog_does(tmp_path):
    right = Dataset.open(davis.build("dog", tmp_path / "dog", DATA)).subject_frame()
    left = Dataset.open(davis.build("dog-agility", tmp_path / "agility", DATA)).subject_frame()
    # camera +X is image-right; the dog faces right, the agility dog (running leftwards) left
    assert right.axes[:, 0] @ [1.0, 0.0, 0.0] > 0.99
    assert left.axes[:, 0] @ [1.0, 0.0, 0.0] < -0.99
    assert np.allclose(right.axes[:, 1], [0.0, 0.0, 1.0]) and np.allclose(left.axes[:, 1], [0.0, 0.0, 1.0])


def test_true_masks_replace_the_segmentation_in_the_capture_scene(blender, tmp_path):
    """bench.run --true-masks: the capture scene's cached masks are the dataset's ground truth
    on every segmented frame, so the fit and the tracker see perfect masks."""
    from contour_mocap.bench import capture_scene, datasets
    from contour_mocap.core.segment_cache import MaskCache
    from contour_mocap.operators.segment import cache_folder
    from contour_mocap.operators.segment_bridge import clip_source

    dataset = datasets.build("demo", tmp_path / "footage", DATA, frames=6, size=(320, 180))
    capture_scene.build(dataset.root, tmp_path / "scene.blend", true_masks=True)
    clip = blender.context.scene.active_clip
    cache = MaskCache(cache_folder(clip, clip.contour_mocap_segment))
    names = clip_source(clip).names
    segmented = [index for index, name in enumerate(names) if cache.has(name)]
    assert segmented == list(range(dataset.initial_frame, len(names)))
    for index in segmented:
        assert np.array_equal(cache.read(names[index], (180, 320)), dataset.read_mask(index))
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args(["--dataset", "demo", "--out", "x.json", "--true-masks"]).true_masks
    assert not parser.parse_args(["--dataset", "demo", "--out", "x.json"]).true_masks


def test_setting_overrides_reach_track_forward_s_settings_and_are_undone():
    """bench.run --setting: Track Forward's settings (built by its operator from its options)
    carry the overrides, typed as the defaults, over the options; the plain settings class comes
    back after the run, and the settings still pickle for the tracker's second process."""
    import pickle
    from types import SimpleNamespace

    from contour_mocap.bench import setting_overrides
    from contour_mocap.core.errors import InputError
    from contour_mocap.core.silhouette_tracker import SilhouetteTrackerSettings
    from contour_mocap.operators import tracking

    items = ["reach_share=0.005", "swap_test=false", "iterations=12", "root_depth=1"]
    values = setting_overrides.parsed(SilhouetteTrackerSettings, items)
    assert values == {"reach_share": 0.005, "swap_test": False, "iterations": 12, "root_depth": True}
    assert setting_overrides.unknown([SilhouetteTrackerSettings], items + ["no_such=1"]) == ["no_such"]
    with pytest.raises(InputError, match="NAME=VALUE"):
        setting_overrides.parsed(SilhouetteTrackerSettings, ["reach_share"])
    options = SimpleNamespace(solver="silhouette", turns=True, depth=False, leg_abduction=False, relabel_legs=False)
    with setting_overrides.installed(tracking, "SilhouetteTrackerSettings", values):
        settings = tracking._TrackerOptions._settings(options)
    assert type(settings) is SilhouetteTrackerSettings
    assert (settings.reach_share, settings.swap_test, settings.iterations) == (0.005, False, 12)
    assert settings.root_depth and settings.root_yaw and settings.relabel_iterations == 0
    assert pickle.loads(pickle.dumps(settings)) == settings
    assert tracking.SilhouetteTrackerSettings is SilhouetteTrackerSettings
    assert tracking._TrackerOptions._settings(options).reach_share == SilhouetteTrackerSettings.reach_share
