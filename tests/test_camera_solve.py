"""Camera solve end to end: footage of a textured scene filmed by a moving camera is rendered once
per session, then solved headless through the real operators (tracked by Blender, or from
imported tracks written from the ground truth), and the solved path is compared with the true one.
"""

import subprocess
from pathlib import Path

import numpy as np
import pytest

from contour_mocap.core.camera import FrameCamera, intrinsics_from_blender
from contour_mocap.core.similarity import apply_similarity, similarity_fit
from contour_mocap.core.tracks import Track, write_tracks_csv, write_tracks_json

REPO = Path(__file__).resolve().parent.parent
FRAMES, WIDTH, HEIGHT = 48, 640, 360
LENS, SENSOR = 30.0, 36.0
TRUE_INTRINSICS = intrinsics_from_blender(lens=LENS, sensor_width=SENSOR, sensor_height=24.0, sensor_fit="AUTO",
                                          shift_x=0.0, shift_y=0.0, width=WIDTH, height=HEIGHT)
# Boxes on the ground: (centre, edge length, yaw)
BOXES = (((-1.5, 0.5, 0.5), 1.0, -0.6), ((1.2, 1.5, 0.75), 1.5, 0.48),
         ((0.2, -0.8, 0.3), 0.6, 0.08), ((2.5, -0.5, 0.4), 0.8, 1.0))


def look_at(eye, target):
    """Blender camera-to-world matrix at `eye` looking at `target`, +Z world up."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross((0.0, 0.0, 1.0), back)
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(back, right), back, eye
    return m


def true_path():
    """(FRAMES, 4, 4) camera-to-world: a sideways dolly with a rise, always aimed into the set."""
    mats = []
    for s in np.linspace(0.0, 1.0, FRAMES):
        eye = (-2.5 + 5.0 * s, -7.0 + 1.0 * s, 1.6 + 0.6 * np.sin(np.pi * s))
        mats.append(look_at(eye, (0.3 * s, 1.0, 0.8)))
    return np.array(mats)


def _noise_texture(path, size=1024, seed=0):
    """Smooth colour noise at three scales: corners everywhere for the feature detector."""
    import cv2
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size, 3))
    for sigma in (1.5, 4.0, 12.0):
        layer = cv2.GaussianBlur(rng.normal(size=(size, size, 3)), (0, 0), sigma)
        img += layer / layer.std()
    img = (img - img.min()) / (img.max() - img.min())
    cv2.imwrite(str(path), (img * 255).astype(np.uint8))


def _render_footage(folder):
    import bpy
    from mathutils import Matrix
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    _noise_texture(folder / "texture.png")
    material = bpy.data.materials.new("Textured")
    nodes = material.node_tree
    tex = nodes.nodes.new("ShaderNodeTexImage")
    tex.image = bpy.data.images.load(str(folder / "texture.png"))
    nodes.links.new(tex.outputs["Color"], nodes.nodes["Principled BSDF"].inputs["Base Color"])

    def textured(obj):
        obj.data.materials.append(material)

    bpy.ops.mesh.primitive_plane_add(size=16, location=(0, 0, 0))
    textured(bpy.context.active_object)
    bpy.ops.mesh.primitive_plane_add(size=10, location=(0, 4, 2.5), rotation=(np.pi / 2, 0, 0))
    textured(bpy.context.active_object)
    for centre, size, yaw in BOXES:
        bpy.ops.mesh.primitive_cube_add(size=size, location=centre, rotation=(0, 0, yaw))
        textured(bpy.context.active_object)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    camera.data.lens, camera.data.sensor_width = LENS, SENSOR
    scene.camera = camera
    render = scene.render
    render.engine = 'BLENDER_WORKBENCH'
    render.resolution_x, render.resolution_y, render.resolution_percentage = WIDTH, HEIGHT, 100
    render.image_settings.file_format = 'PNG'
    shading = scene.display.shading
    shading.light, shading.color_type, shading.show_xray = 'FLAT', 'TEXTURE', False
    scene.display.render_aa = '8'
    scene.view_settings.view_transform = 'Standard'
    for frame, matrix in enumerate(true_path(), start=1):
        camera.matrix_world = Matrix(matrix.tolist())
        render.filepath = str(folder / f"frame_{frame:04d}.png")
        bpy.ops.render.render(write_still=True)


def ground_truth_points():
    """3D points on the set's surfaces: ground, back wall and box tops (named by surface)."""
    rng = np.random.default_rng(7)
    named = [(f"ground_{i:02d}", (x, y, 0.0)) for i, (x, y) in enumerate(rng.uniform((-4, -3), (4, 3.5), (40, 2)))]
    named += [(f"wall_{i:02d}", (x, 4.0, z)) for i, (x, z) in enumerate(rng.uniform((-5, 0.3), (5, 5), (30, 2)))]
    for b, (centre, size, yaw) in enumerate(BOXES):
        c, s = np.cos(yaw), np.sin(yaw)
        for i, (u, v) in enumerate(rng.uniform(-0.45 * size, 0.45 * size, (4, 2))):
            named.append((f"box{b}_{i}", (centre[0] + c * u - s * v, centre[1] + s * u + c * v, centre[2] + size / 2)))
    return [n for n, _ in named], np.array([p for _, p in named])


def ground_truth_tracks():
    """Tracks written from the true projection: every point on every frame where it is in view."""
    names, points = ground_truth_points()
    per_frame = [FrameCamera(TRUE_INTRINSICS, m) for m in true_path()]
    pixels = np.array([cam.project(points) for cam in per_frame])  # (F, N, 2)
    depth = np.array([cam.depth(points) for cam in per_frame])
    inside = (depth > 0) & np.all((pixels > 8) & (pixels < (WIDTH - 8, HEIGHT - 8)), axis=2)
    tracks = []
    for i, name in enumerate(names):
        frames = np.flatnonzero(inside[:, i]) + 1
        if len(frames) >= 15:  # longer than the clean-up threshold, so every track survives
            tracks.append(Track(name, frames, pixels[frames - 1, i]))
    return tracks


@pytest.fixture(scope="session")
def footage(tmp_path_factory):
    """The rendered frames (first file) and the true camera path, rendered once per session."""
    folder = tmp_path_factory.mktemp("camera_footage")
    _render_footage(folder)
    return folder / "frame_0001.png"


def _load_clip(bpy, path):
    clip = bpy.data.movieclips.load(str(path))
    bpy.context.scene.active_clip = clip
    return clip


def fixed_keyframes(bpy, a=1, b=25):
    """Solve from chosen keyframes: Blender's automatic choice costs ~9 s per solve here, so
    only the tests of the default path pay for it."""
    settings = bpy.context.scene.contour_mocap_camera
    settings.auto_keyframes, settings.keyframe_a, settings.keyframe_b = False, a, b


def solved_centres(bpy):
    """Camera centres of the scene camera on every frame, through the P_f bridge."""
    from contour_mocap.operators.camera_bridge import cameras_for_frames
    scene = bpy.context.scene
    return np.array([c.centre for c in cameras_for_frames(scene, scene.camera, range(1, FRAMES + 1))])


def path_error(centres):
    """Largest distance between similarity-aligned solved centres and true ones, / path length."""
    truth = true_path()[:, :3, 3]
    scale, rotation, translation = similarity_fit(centres, truth)
    aligned = apply_similarity(scale, rotation, translation, centres)
    length = np.linalg.norm(np.diff(truth, axis=0), axis=1).sum()
    return np.linalg.norm(aligned - truth, axis=1).max() / length


def marker_reprojection(bpy):
    """Mean pixel distance between every track marker and its bundle projected by the bridge's P_f."""
    from contour_mocap.core.camera import pixels_from_clip
    from contour_mocap.operators.camera_bridge import cameras_for_frames
    scene = bpy.context.scene
    clip = scene.active_clip
    cams = cameras_for_frames(scene, scene.camera, range(1, FRAMES + 1))
    errors = []
    for track in clip.tracking.tracks:
        if not track.has_bundle:
            continue
        bundle = np.array(track.bundle)
        for marker in track.markers:
            if marker.mute or not 1 <= marker.frame <= FRAMES:
                continue
            seen = pixels_from_clip(marker.co, *clip.size)[0]
            errors.append(np.linalg.norm(cams[marker.frame - 1].project(bundle)[0] - seen))
    return float(np.mean(errors)), len(errors)


@pytest.mark.slow
def test_solve_camera_recovers_the_true_path(footage, blender):
    bpy = blender
    clip = _load_clip(bpy, footage)
    settings = bpy.context.scene.contour_mocap_camera
    settings.focal_length = 24.0  # a wrong start: the solver has to refine it to the true 30 mm
    assert bpy.ops.contour_mocap.solve_camera() == {'FINISHED'}
    clip = bpy.context.scene.active_clip
    recon = clip.tracking.reconstruction
    assert recon.is_valid and len(recon.cameras) == FRAMES
    assert recon.average_error < 0.3
    assert clip.tracking.camera.focal_length == pytest.approx(LENS, rel=0.02)
    assert len(bpy.data.movieclips) == 1 and clip.name == "frame_0001.png"

    assert bpy.ops.contour_mocap.setup_scene() == {'FINISHED'}
    error = path_error(solved_centres(bpy))
    mean, count = marker_reprojection(bpy)
    print(f"\nsolve: {len(clip.tracking.tracks)} tracks, error {recon.average_error:.3f} px, focal "
          f"{clip.tracking.camera.focal_length:.2f} mm (true {LENS}), path error {100 * error:.3f} % of its length, "
          f"P_f reprojection {mean:.3f} px over {count} markers")
    assert error < 0.01
    assert count > 500 and mean < 0.3


@pytest.mark.parametrize("suffix", [".csv", ".json"])
def test_imported_ground_truth_tracks_solve_to_the_same_accuracy(footage, blender, tmp_path, suffix):
    bpy = blender
    _load_clip(bpy, footage)
    tracks = ground_truth_tracks()
    path = tmp_path / f"tracks{suffix}"
    (write_tracks_csv if suffix == ".csv" else write_tracks_json)(path, tracks)
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(path)) == {'FINISHED'}
    clip = bpy.context.scene.active_clip
    assert sorted(t.name for t in clip.tracking.tracks) == sorted(t.name for t in tracks)
    recon = clip.tracking.reconstruction
    assert recon.is_valid and recon.average_error < 0.3
    assert bpy.ops.contour_mocap.setup_scene() == {'FINISHED'}
    error, (mean, _) = path_error(solved_centres(bpy)), marker_reprojection(bpy)
    print(f"\nimported {suffix}: {len(tracks)} tracks, error {recon.average_error:.4f} px, focal "
          f"{clip.tracking.camera.focal_length:.3f} mm, path error {100 * error:.4f} %, P_f {mean:.4f} px")
    assert error < 0.01 and mean < 0.3


def test_ground_from_three_tracks_puts_the_ground_in_the_x_z_plane(footage, blender, tmp_path):
    from contour_mocap.operators.camera_bridge import subject_frame
    bpy = blender
    _load_clip(bpy, footage)
    path = tmp_path / "tracks.csv"
    write_tracks_csv(path, ground_truth_tracks())
    fixed_keyframes(bpy)
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(path)) == {'FINISHED'}
    assert bpy.ops.contour_mocap.setup_scene() == {'FINISHED'}
    clip = bpy.context.scene.active_clip
    ground = [t for t in clip.tracking.tracks if t.name.startswith("ground_") and t.has_bundle]
    for track in clip.tracking.tracks:
        track.select = track in ground[:2]
    plane = bpy.context.scene.contour_mocap_camera.subject_plane
    before = [tuple(row) for row in plane.matrix_world]
    with pytest.raises(RuntimeError, match="exactly three tracks"):
        bpy.ops.contour_mocap.set_ground_from_tracks()
    assert [tuple(row) for row in plane.matrix_world] == before
    for track in clip.tracking.tracks:
        track.select = track in ground[:3]
    assert bpy.ops.contour_mocap.set_ground_from_tracks() == {'FINISHED'}
    frame = subject_frame(bpy.context.scene)
    heights = frame.to_local(np.array([t.bundle for t in ground]))[:, 1]
    spread = np.ptp(frame.to_local(np.array([t.bundle for t in ground]))[:, [0, 2]], axis=0).max()
    assert np.abs(heights).max() < 1e-3 * spread  # every ground track lies on the new ground
    camera = bpy.context.scene.camera
    assert frame.to_local(np.array(camera.matrix_world.translation))[0, 1] > 0  # camera above ground


def _scene_state(bpy):
    scene = bpy.context.scene
    return (sorted(o.name for o in bpy.data.objects), sorted(c.name for c in bpy.data.movieclips),
            scene.frame_start, scene.frame_end, scene.frame_current, scene.render.resolution_x,
            scene.render.resolution_y, scene.camera and scene.camera.name,
            scene.active_clip and scene.active_clip.name,
            [(t.name, len(t.markers)) for c in bpy.data.movieclips for t in c.tracking.tracks],
            [c.tracking.reconstruction.is_valid for c in bpy.data.movieclips])


def test_too_few_tracks_is_reported_and_changes_nothing(footage, blender, tmp_path):
    bpy = blender
    _load_clip(bpy, footage)
    path = tmp_path / "few.csv"
    write_tracks_csv(path, ground_truth_tracks()[:5])
    before = _scene_state(bpy)
    with pytest.raises(RuntimeError, match="too few tracks"):
        bpy.ops.contour_mocap.import_tracks(filepath=str(path))
    assert _scene_state(bpy) == before


def test_tracks_outside_the_clip_are_reported_and_change_nothing(footage, blender, tmp_path):
    bpy = blender
    _load_clip(bpy, footage)
    tracks = ground_truth_tracks()
    late = Track("late", np.array([FRAMES, FRAMES + 1]), np.array([(10.0, 10.0), (11.0, 10.0)]))
    write_tracks_json(tmp_path / "late.json", tracks + [late])
    before = _scene_state(bpy)
    with pytest.raises(RuntimeError, match=f"'late' has a marker on frame {FRAMES + 1}, outside the clip's frames"):
        bpy.ops.contour_mocap.import_tracks(filepath=str(tmp_path / "late.json"))
    assert _scene_state(bpy) == before


def test_blank_footage_has_nothing_to_track(blender, tmp_path):
    import cv2
    bpy = blender
    for frame in range(1, 13):
        cv2.imwrite(str(tmp_path / f"blank_{frame:04d}.png"), np.full((90, 160, 3), 128, np.uint8))
    _load_clip(bpy, tmp_path / "blank_0001.png")
    before = _scene_state(bpy)
    with pytest.raises(RuntimeError, match="too few tracks"):
        bpy.ops.contour_mocap.solve_camera()
    assert _scene_state(bpy) == before


def test_setup_without_a_solve_is_reported_and_changes_nothing(footage, blender):
    bpy = blender
    _load_clip(bpy, footage)
    before = _scene_state(bpy)
    with pytest.raises(RuntimeError, match="no camera solve"):
        bpy.ops.contour_mocap.setup_scene()
    assert _scene_state(bpy) == before


@pytest.mark.parametrize("auto_keyframes,message", [
    (False, "Failed to solve the motion"),  # Blender's solver gives up
    (True, "does not track well enough to solve"),  # it solves badly, cleaning leaves too few tracks
])
def test_a_failed_solve_keeps_the_previous_solve(footage, blender, tmp_path, auto_keyframes, message):
    bpy = blender
    _load_clip(bpy, footage)
    good = tmp_path / "good.csv"
    write_tracks_csv(good, ground_truth_tracks())
    fixed_keyframes(bpy)
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(good)) == {'FINISHED'}
    error_before = bpy.context.scene.active_clip.tracking.reconstruction.average_error
    # Tracks that belong to no rigid scene: every marker jumps at random.
    rng = np.random.default_rng(3)
    frames = np.arange(1, FRAMES + 1)
    noise = [Track(f"noise_{i}", frames, rng.uniform((0, 0), (WIDTH, HEIGHT), (FRAMES, 2))) for i in range(12)]
    bad = tmp_path / "noise.csv"
    write_tracks_csv(bad, noise)
    bpy.context.scene.contour_mocap_camera.auto_keyframes = auto_keyframes
    before = _scene_state(bpy)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.contour_mocap.import_tracks(filepath=str(bad))
    assert _scene_state(bpy) == before
    assert bpy.context.scene.active_clip.tracking.reconstruction.average_error == error_before


def test_solve_command_imports_tracks_sets_up_and_saves(footage, blender, tmp_path):
    bpy = blender
    _load_clip(bpy, footage)
    blend, out, tracks = tmp_path / "scene.blend", tmp_path / "solved.blend", tmp_path / "tracks.json"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    write_tracks_json(tracks, ground_truth_tracks())
    launcher = REPO / "tools" / "contour-mocap"
    result = subprocess.run([str(launcher), "solve", "--blend", str(blend), "--tracks", str(tracks),
                             "--keyframes", "1", "25", "--setup-scene", "--output", str(out)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    error = float(next(line for line in result.stdout.splitlines() if line.startswith("solve error:")).split()[2])
    assert error < 0.3
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    assert scene.active_clip.tracking.reconstruction.is_valid
    assert [c.type for c in scene.camera.constraints] == ['CAMERA_SOLVER']
    assert path_error(solved_centres(bpy)) < 0.01

    missing = subprocess.run([str(launcher), "solve", "--blend", str(tmp_path / "nope.blend")],
                             capture_output=True, text=True, timeout=120)
    assert missing.returncode == 1
    assert missing.stderr.strip().splitlines()[-1].startswith("contour_mocap: error:")


LENSES = {  # Blender tracking-camera settings of each distortion model
    "POLYNOMIAL": dict(k1=-0.12, k2=0.03, k3=-0.01),
    "DIVISION": dict(division_k1=-0.1, division_k2=0.02),
    "NUKE": dict(nuke_k1=-0.08, nuke_k2=0.01),
    "BROWN": dict(brown_k1=-0.1, brown_k2=0.02, brown_k3=-0.005, brown_k4=0.001, brown_p1=0.004, brown_p2=-0.003),
}


def distorted_tracks(intrinsics):
    """ground_truth_tracks' points seen through a distorting lens (core's model of it)."""
    names, points = ground_truth_points()
    keep = {t.name: t.frames for t in ground_truth_tracks()}
    per_frame = [FrameCamera(intrinsics, m) for m in true_path()]
    tracks = []
    for i, name in enumerate(names):
        if name in keep:
            frames = keep[name]
            pixels = np.array([per_frame[f - 1].project(points[i])[0] for f in frames])
            tracks.append(Track(name, frames, pixels))
    return tracks


# Pixel aspects for which the frame height over the aspect is a whole number of pixels: Blender
# hands markers to the solver scaled to int(height / aspect) rows, which otherwise stretches the
# solve by the rounding (0.3 % for 360 rows at 1.3, see docs/camera.md).
@pytest.mark.parametrize("model,pixel_aspect", [(m, 1.0) for m in LENSES] + [("BROWN", 1.5), ("NUKE", 0.75)])
def test_solver_agrees_with_core_distortion(footage, blender, tmp_path, model, pixel_aspect):
    """Tracks distorted by core's lens model, solved by Blender with that lens known, fit to ~0 px,
    and the set-up scene's P_f with the clip's lens lands on every marker: core and Blender's
    tracker apply the same model (in marker space, pixel aspect included)."""
    from contour_mocap.operators.camera_bridge import clip_intrinsics
    bpy = blender
    clip = _load_clip(bpy, footage)
    lens = clip.tracking.camera
    lens.sensor_width, lens.pixel_aspect, lens.distortion_model = SENSOR, pixel_aspect, model
    for key, value in LENSES[model].items():
        setattr(lens, key, value)
    lens.focal_length = LENS
    intrinsics = clip_intrinsics(clip)
    assert not intrinsics.distortion.is_identity and intrinsics.pixel_aspect == pytest.approx(pixel_aspect)
    path = tmp_path / "distorted.csv"
    tracks = distorted_tracks(intrinsics)
    write_tracks_csv(path, tracks)
    undistorted = np.concatenate([t.pixels for t in ground_truth_tracks()])
    assert np.abs(np.concatenate([t.pixels for t in tracks]) - undistorted).max() > 5.0  # a visible lens

    settings = bpy.context.scene.contour_mocap_camera
    settings.focal_length, settings.sensor_width, settings.refine_focal = LENS, SENSOR, False
    fixed_keyframes(bpy)
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(path), target_error=0.02) == {'FINISHED'}
    clip = bpy.context.scene.active_clip
    # Measured ~0.007 px; a tangential sign or pixel-aspect slip in core gives 0.08-0.15 px.
    assert clip.tracking.reconstruction.average_error < 0.02
    assert bpy.ops.contour_mocap.setup_scene() == {'FINISHED'}
    assert path_error(solved_centres(bpy)) < 0.001
    assert marker_reprojection(bpy)[0] < 0.02  # P_f plus the clip's lens land on the markers


def _angle_deg(r):
    return np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)))


def test_tripod_solve_of_a_panning_camera(footage, blender, tmp_path):
    """A camera that only turns: the tripod solver recovers every frame's rotation."""
    bpy = blender
    _load_clip(bpy, footage)
    path = [look_at((0.0, -7.0, 1.6), (-2.0 + 4.0 * s, 1.0, 0.6 + 0.5 * s)) for s in np.linspace(0, 1, FRAMES)]
    names, points = ground_truth_points()
    cams = [FrameCamera(TRUE_INTRINSICS, m) for m in path]
    tracks = []
    for i, name in enumerate(names):
        pixels = np.array([c.project(points[i])[0] for c in cams])
        depth = np.array([c.depth(points[i])[0] for c in cams])
        inside = np.flatnonzero((depth > 0) & np.all((pixels > 8) & (pixels < (WIDTH - 8, HEIGHT - 8)), axis=1))
        run = inside[: np.argmax(np.diff(np.append(inside, 10 ** 6)) != 1) + 1] if len(inside) else inside
        if len(run) >= 15:  # the first contiguous run in view
            tracks.append(Track(name, run + 1, pixels[run]))
    write_tracks_csv(tmp_path / "pan.csv", tracks)
    settings = bpy.context.scene.contour_mocap_camera
    settings.tripod, settings.focal_length, settings.sensor_width = True, LENS, SENSOR
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(tmp_path / "pan.csv")) == {'FINISHED'}
    clip = bpy.context.scene.active_clip
    assert clip.tracking.settings.use_tripod_solver
    recon = clip.tracking.reconstruction
    assert recon.is_valid and recon.average_error < 0.3 and len(recon.cameras) == FRAMES
    solved = {c.frame: np.array(c.matrix)[:3, :3] for c in recon.cameras}
    true_rel = [path[0][:3, :3].T @ m[:3, :3] for m in path]
    solved_rel = [solved[1].T @ solved[f] for f in range(1, FRAMES + 1)]
    errors = [_angle_deg(t.T @ s) for t, s in zip(true_rel, solved_rel)]
    assert max(errors) < 0.1
    assert _angle_deg(true_rel[-1]) > 20  # the pan is real


def test_chosen_keyframes_are_used(footage, blender, tmp_path):
    bpy = blender
    _load_clip(bpy, footage)
    write_tracks_csv(tmp_path / "tracks.csv", ground_truth_tracks())
    settings = bpy.context.scene.contour_mocap_camera
    settings.auto_keyframes, settings.keyframe_a, settings.keyframe_b = False, 5, 25
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(tmp_path / "tracks.csv")) == {'FINISHED'}
    clip = bpy.context.scene.active_clip
    tracking_object = clip.tracking.objects.active
    assert not clip.tracking.settings.use_keyframe_selection
    assert (tracking_object.keyframe_a, tracking_object.keyframe_b) == (5, 25)
    assert clip.tracking.reconstruction.average_error < 0.3
    assert bpy.ops.contour_mocap.setup_scene() == {'FINISHED'}
    assert path_error(solved_centres(bpy)) < 0.01


def test_fixed_camera_scene_keeps_its_camera(footage, blender):
    from contour_mocap.operators.camera_bridge import projection_for_frame, subject_frame
    bpy = blender
    _load_clip(bpy, footage)
    assert bpy.ops.contour_mocap.set_fixed_camera(focal_length=28.0, location=(0, -6, 1.5),
                                                   rotation=(1.4, 0, 0)) == {'FINISHED'}
    scene = bpy.context.scene
    camera = scene.camera
    before = projection_for_frame(scene, camera, 1)
    assert bpy.ops.contour_mocap.setup_scene(follow_solve=False) == {'FINISHED'}
    assert not camera.constraints
    np.testing.assert_allclose(projection_for_frame(scene, camera, 30), before)
    assert (scene.frame_start, scene.frame_end) == (1, FRAMES)
    assert (scene.render.resolution_x, scene.render.resolution_y) == (WIDTH, HEIGHT)
    backgrounds = camera.data.background_images
    assert camera.data.show_background_images and [b.clip for b in backgrounds] == [scene.active_clip]
    np.testing.assert_allclose(subject_frame(scene).axes[:, 1], (0, 0, 1), atol=1e-6)  # up = world Z


def subject_tracks_and_masks(folder):
    """Tracks on a disc sliding across the frame (a subject walking through the static set), and
    its mask on every frame, written as a Segment Subject cache named after the footage's frames."""
    import cv2
    folder.mkdir()
    centres = np.column_stack([np.linspace(120, WIDTH - 120, FRAMES), np.full(FRAMES, 0.55 * HEIGHT)])
    offsets = np.random.default_rng(5).uniform(-30, 30, (12, 2))
    frames = np.arange(1, FRAMES + 1)
    tracks = [Track(f"subject_{i}", frames, centres + offset) for i, offset in enumerate(offsets)]
    for frame, centre in zip(frames, centres):
        mask = np.zeros((HEIGHT, WIDTH), np.uint8)
        cv2.circle(mask, tuple(int(v) for v in centre), 45, 255, -1)
        cv2.imwrite(str(folder / f"frame_{frame:04d}.png"), mask)
    return tracks


def test_markers_on_the_segmented_subject_are_left_out_of_the_solve(footage, blender, tmp_path):
    """A subject moving through the set carries tracks that no static scene explains: without its
    masks cleaning deletes the set's tracks with them and the solve fails, as on the demo footage;
    with the masks cached its markers are muted before the solve and the set solves exactly."""
    bpy = blender
    clip = _load_clip(bpy, footage)
    subject = subject_tracks_and_masks(tmp_path / "masks")
    path = tmp_path / "tracks.csv"
    write_tracks_csv(path, ground_truth_tracks() + subject)
    fixed_keyframes(bpy)
    with pytest.raises(RuntimeError, match="does not track well enough to solve"):
        bpy.ops.contour_mocap.import_tracks(filepath=str(path))

    clip.contour_mocap_segment.cache_dir = str(tmp_path / "masks")
    assert bpy.ops.contour_mocap.import_tracks(filepath=str(path)) == {'FINISHED'}
    clip = bpy.context.scene.active_clip
    recon = clip.tracking.reconstruction
    on_subject = [t for t in clip.tracking.tracks if t.name.startswith("subject_")]
    assert recon.is_valid and recon.average_error < 0.3
    assert not any(t.has_bundle for t in on_subject)
    assert bpy.ops.contour_mocap.setup_scene() == {'FINISHED'}
    assert path_error(solved_centres(bpy)) < 0.01
