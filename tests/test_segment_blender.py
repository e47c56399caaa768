"""The Segment Subject operator in bpy, on a movie clip loaded from the DAVIS dog-agility frames."""

import cv2
import numpy as np
import pytest

from contour_mocap.core.segment import SegmentSettings

from conftest import data_path


def _truth(name):
    path = data_path("davis2016_480p", "Annotations", "480p", "dog-agility", f"{name}.png")
    return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) > 127


def _jaccard(a, b):
    return float(np.logical_and(a, b).sum() / np.logical_or(a, b).sum())


@pytest.fixture
def clip(blender, tmp_path):
    bpy = blender
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shot.blend"))
    first = data_path("davis2016_480p", "JPEGImages", "480p", "dog-agility", "00000.jpg")
    clip = bpy.data.movieclips.load(str(first))
    bpy.context.scene.active_clip = clip
    return clip


def _mask_from_truth(bpy, width, height):
    """A Blender Mask datablock outlining the ground truth of frame 0 (mask space, y squeezed)."""
    contours, _ = cv2.findContours(_truth("00000").astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    mask = bpy.data.masks.new("Dog")
    layer = mask.layers.new(name="Outline")
    for contour in contours:
        polygon = cv2.approxPolyDP(contour, 1.0, True)[:, 0].astype(np.float64)
        if len(polygon) < 3:
            continue
        spline = layer.splines.new()
        spline.points.add(len(polygon) - 1)
        spline.use_cyclic = True
        for point, (x, y) in zip(spline.points, polygon):
            u, v = (x + 0.5) / width, 1.0 - (y + 0.5) / height
            co = (u, (v - 0.5) * height / width + 0.5)
            point.co = co
            point.handle_left = co
            point.handle_right = co
    return mask


def _six_frames_from_the_truth(bpy, clip):
    """The clip's segmentation settings: its first six frames from a Mask of frame 0's truth."""
    settings = clip.contour_mocap_segment
    settings.init_source = 'MASK'
    settings.mask = _mask_from_truth(bpy, *clip.size)
    settings.frame_start = clip.frame_start
    settings.frame_end = clip.frame_start + 5
    return settings


def test_segment_from_a_mask_datablock(blender, clip, tmp_path):
    bpy = blender
    settings = _six_frames_from_the_truth(bpy, clip)
    assert bpy.ops.contour_mocap.segment() == {'FINISHED'}
    assert settings.cache_dir.startswith("//")
    folder = tmp_path / settings.cache_dir[2:]
    assert sorted(p.name for p in folder.glob("*.png")) == [f"{i:05d}.png" for i in range(6)]
    first = cv2.imread(str(folder / "00000.png"), cv2.IMREAD_GRAYSCALE) > 127
    assert _jaccard(first, _truth("00000")) > 0.95  # the Mask datablock lands where it was drawn
    fifth = cv2.imread(str(folder / "00004.png"), cv2.IMREAD_GRAYSCALE) > 127
    assert _jaccard(fifth, _truth("00004")) > 0.3
    assert (folder / "keys" / "00000.png").is_file()


def test_the_seed_reaches_the_cut_and_the_same_seed_gives_the_same_masks(blender, clip, tmp_path):
    """Segment Subject's Seed is the colour models' sampling seed: another seed moves some edge
    pixels (what bench.seeds measures the benchmark's spread with); the same seed, run again,
    writes the same masks byte for byte."""
    bpy = blender
    settings = _six_frames_from_the_truth(bpy, clip)

    def masks(seed):
        settings.seed = seed
        assert bpy.ops.contour_mocap.segment() == {'FINISHED'}
        folder = tmp_path / settings.cache_dir[2:]
        return [(folder / f"{i:05d}.png").read_bytes() for i in range(6)]

    default = masks(SegmentSettings().seed)
    other = masks(1)
    assert masks(SegmentSettings().seed) == default
    assert other[0] == default[0] and other[1:] != default[1:]   # the key frame is the artist's



def _masks_with(bpy, settings, tmp_path, name, value):
    """The six cached masks (bytes) of a run with the clip's segmentation property `name` set
    to `value`, checked to reach the core's settings."""
    from contour_mocap.operators.segment import segment_settings

    setattr(settings, name, value)
    assert getattr(segment_settings(settings), name) == value
    assert bpy.ops.contour_mocap.segment() == {'FINISHED'}
    folder = tmp_path / settings.cache_dir[2:]
    return [(folder / f"{i:05d}.png").read_bytes() for i in range(6)]


def test_the_edge_band_reaches_the_cut(blender, clip, tmp_path):
    """Segment Subject's Edge Band is how far the finer edge cut may move the edge: the core gets
    the property's value, and a narrower band writes other masks after the key frame (the key
    is the artist's)."""
    settings = _six_frames_from_the_truth(blender, clip)
    assert settings.refine_band == SegmentSettings().refine_band
    wide = _masks_with(blender, settings, tmp_path, "refine_band", SegmentSettings().refine_band)
    narrow = _masks_with(blender, settings, tmp_path, "refine_band", 4.0)
    assert wide[0] == narrow[0] and all(w != n for w, n in zip(wide[1:], narrow[1:]))


def test_the_edge_cut_reaches_the_cut(blender, clip, tmp_path):
    """Segment Subject's Edge Cut picks how the finer edge cut decides: the core gets the
    property's value, the graph cut is the default, and the filter writes other masks after the
    key frame."""
    settings = _six_frames_from_the_truth(blender, clip)
    assert settings.refine_cut == SegmentSettings().refine_cut == "graph"
    graph = _masks_with(blender, settings, tmp_path, "refine_cut", "graph")
    filtered = _masks_with(blender, settings, tmp_path, "refine_cut", "filter")
    assert graph[0] == filtered[0] and all(g != f for g, f in zip(graph[1:], filtered[1:]))

def test_segment_from_a_box(blender, clip, tmp_path):
    bpy = blender
    settings = clip.contour_mocap_segment
    ys, xs = np.nonzero(_truth("00000"))
    width, height = clip.size
    settings.init_source = 'BOX'
    settings.box_min = ((xs.min() - 8) / width, 1 - (ys.max() + 8) / height)
    settings.box_max = ((xs.max() + 8) / width, 1 - (ys.min() - 8) / height)
    settings.frame_start = clip.frame_start
    settings.frame_end = clip.frame_start + 1
    assert bpy.ops.contour_mocap.segment() == {'FINISHED'}
    first = cv2.imread(str(tmp_path / settings.cache_dir[2:] / "00000.png"), cv2.IMREAD_GRAYSCALE) > 127
    assert _jaccard(first, _truth("00000")) > 0.5


def test_failed_run_reports_and_writes_nothing(blender, clip, tmp_path):
    bpy = blender
    settings = clip.contour_mocap_segment
    settings.init_source = 'MASK'
    settings.mask = bpy.data.masks.new("Empty")
    with pytest.raises(RuntimeError, match="has no spline"):
        bpy.ops.contour_mocap.segment()
    assert settings.cache_dir == ""
    assert not any(p.is_dir() for p in tmp_path.iterdir())
    settings.mask = None
    with pytest.raises(RuntimeError, match="choose the Mask datablock"):
        bpy.ops.contour_mocap.segment()


def test_correction_without_strokes_is_reported(blender, clip):
    bpy = blender
    clip.contour_mocap_segment.init_source = 'MASK'
    clip.contour_mocap_segment.mask = _mask_from_truth(bpy, *clip.size)
    clip.contour_mocap_segment.frame_end = clip.frame_start + 2
    assert bpy.ops.contour_mocap.segment() == {'FINISHED'}
    bpy.context.scene.frame_set(clip.frame_start + 1)
    with pytest.raises(RuntimeError, match="no strokes"):
        bpy.ops.contour_mocap.segment(correct=True)


def test_mask_datablock_raster_matches_blenders_own_render(blender, tmp_path):
    """Blender is the oracle for Mask coordinates: its compositor renders the Mask datablock at
    the clip's size, and the operator's rasterization must cover the same pixels."""
    bpy = blender
    from contour_mocap.operators.segment_bridge import rasterize_mask

    width, height = 854, 480
    mask = _mask_from_truth(bpy, width, height)
    for spline in mask.layers[0].splines:
        for point in spline.points:
            point.handle_left_type = point.handle_right_type = 'VECTOR'
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.engine = 'BLENDER_WORKBENCH'
    scene.render.use_compositing = True
    tree = bpy.data.node_groups.new("Mask Render", 'CompositorNodeTree')
    tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
    node = tree.nodes.new('CompositorNodeMask')
    node.mask = mask
    tree.links.new(node.outputs[0], tree.nodes.new('NodeGroupOutput').inputs[0])
    scene.compositing_node_group = tree
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    scene.render.filepath = str(tmp_path / "mask.png")
    bpy.ops.render.render(write_still=True)
    rendered = cv2.imread(str(tmp_path / "mask.png"), cv2.IMREAD_GRAYSCALE) > 127
    ours = rasterize_mask(mask, (width, height))
    assert _jaccard(ours, rendered) > 0.97
    assert _jaccard(ours, _truth("00000")) > 0.95


def _annotation_stroke(bpy, clip, frame, layer_name, points):
    """An annotation stroke on the clip at `frame` through normalized points (bottom-up 0..1).

    Strokes cannot be created from Python; the annotate operator draws one in a Clip Editor,
    then its points are placed where the test wants them."""
    window = bpy.context.window_manager.windows[0]
    area = max(window.screen.areas, key=lambda a: a.width * a.height)
    area.type = 'CLIP_EDITOR'
    space = area.spaces.active
    space.clip = clip
    region = next(r for r in area.regions if r.type == 'WINDOW')
    bpy.context.scene.frame_set(frame)
    elements = [dict(name="", location=(0, 0, 0), mouse=(10 + i, 10 + i), mouse_event=(10 + i, 10 + i),
                     is_start=(i == 0), pressure=1.0, size=1.0, time=float(i), x_tilt=0.0, y_tilt=0.0)
                for i in range(len(points))]
    with bpy.context.temp_override(window=window, screen=window.screen, area=area, region=region,
                                   space_data=space, edit_movieclip=clip, scene=bpy.context.scene):
        assert bpy.ops.gpencil.annotate(mode='DRAW', stroke=elements, wait_for_input=False) == {'FINISHED'}
    assert len(clip.annotation.layers) == 1  # the operator drew into the clip's one layer
    layer = clip.annotation.layers[0]
    layer.info = layer_name
    stroke = next(f for f in layer.frames if f.frame_number == frame).strokes[-1]
    assert len(stroke.points) == len(points)
    for point, (u, v) in zip(stroke.points, points):
        point.co = (u, v, 0.0)


def test_correction_with_keep_strokes_re_propagates_forward_only(blender, clip, tmp_path):
    bpy = blender
    settings = clip.contour_mocap_segment
    width, height = clip.size
    # A poor start: the first mask is the ground truth shrunk by 20 px.
    poor = cv2.erode(_truth("00000").astype(np.uint8), np.ones((41, 41), np.uint8)) > 0
    contours, _ = cv2.findContours(poor.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    mask = bpy.data.masks.new("Poor")
    spline = mask.layers.new(name="Outline").splines.new()
    polygon = cv2.approxPolyDP(max(contours, key=cv2.contourArea), 1.0, True)[:, 0].astype(np.float64)
    spline.points.add(len(polygon) - 1)
    spline.use_cyclic = True
    for point, (x, y) in zip(spline.points, polygon):
        u, v = (x + 0.5) / width, 1.0 - (y + 0.5) / height
        point.co = point.handle_left = point.handle_right = (u, (v - 0.5) * height / width + 0.5)
    settings.init_source = 'MASK'
    settings.mask = mask
    settings.frame_start, settings.frame_end = clip.frame_start, clip.frame_start + 8
    assert bpy.ops.contour_mocap.segment() == {'FINISHED'}
    folder = tmp_path / settings.cache_dir[2:]
    before = {p.name: p.read_bytes() for p in folder.glob("*.png")}
    # Keep strokes along the parts of frame 4 (scene frame 5) that the shrunk mask misses.
    truth = _truth("00004")
    cached = cv2.imread(str(folder / "00004.png"), cv2.IMREAD_GRAYSCALE) > 127
    missed = cv2.erode((truth & ~cached).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    ys, xs = np.nonzero(missed)
    order = np.argsort(xs)[:: max(len(xs) // 40, 1)]
    dots = [((x + 0.5) / width, 1.0 - (y + 0.5) / height) for x, y in zip(xs[order], ys[order])]
    for dot in dots:
        _annotation_stroke(bpy, clip, clip.frame_start + 4, "Keep", [dot])
    assert bpy.ops.contour_mocap.segment(correct=True) == {'FINISHED'}
    after = {p.name: p.read_bytes() for p in folder.glob("*.png")}
    assert all(after[f"{i:05d}.png"] == before[f"{i:05d}.png"] for i in range(4))
    corrected = cv2.imread(str(folder / "00004.png"), cv2.IMREAD_GRAYSCALE) > 127
    assert _jaccard(corrected, truth) > _jaccard(cached, truth) + 0.05
    assert (folder / "keys" / "00004.png").is_file()
    assert any(after[f"{i:05d}.png"] != before[f"{i:05d}.png"] for i in range(5, 9))
    # Segmenting the whole range again keeps the correction: it is a key frame now.
    assert bpy.ops.contour_mocap.segment() == {'FINISHED'}
    assert (folder / "00004.png").read_bytes() == after["00004.png"]
