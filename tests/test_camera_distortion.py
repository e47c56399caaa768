"""Lens distortion oracle: Blender's compositor Movie Distortion node (Blender's tracker code)
distorts an image of small blobs; the blobs must land where core's model puts them.

The node moves its output canvas by a constant offset, so the blob on the principal point, which
every model leaves in place, measures that offset; every other blob must then match within 0.15 px (measured: 0.03-0.09 px).

Square pixels only: the node applies the model to raw pixel rows, while the tracker (markers,
solve) scales rows by 1/pixel_aspect; core follows the tracker, which test_camera_solve checks
through solves of distorted tracks.
"""

import numpy as np
import pytest

from contour_mocap.core.camera import Distortion, Intrinsics

W, H, FOCAL = 320, 180, 250.0
BLOB_SIGMA = 2.0

MODELS = {
    "POLYNOMIAL": dict(k1=-0.12, k2=0.03, k3=-0.01),
    "DIVISION": dict(division_k1=-0.1, division_k2=0.02),
    "NUKE": dict(nuke_k1=-0.08, nuke_k2=0.01),
    "BROWN": dict(brown_k1=-0.1, brown_k2=0.02, brown_k3=-0.005, brown_k4=0.001, brown_p1=0.01, brown_p2=-0.006),
}


def _core_distortion(model, values):
    plain = {key.split("_")[-1]: value for key, value in values.items()}
    return Distortion(model, **plain)


def _blob_image(centres):
    yy, xx = np.mgrid[0:H, 0:W] + 0.5  # pixel centres, origin top-left
    img = np.zeros((H, W))
    for x, y in centres:
        img += np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * BLOB_SIGMA ** 2))
    return img


def _centroid(img, near, radius=7):
    x0, y0 = int(near[0]), int(near[1])
    rows, cols = slice(max(0, y0 - radius), y0 + radius + 1), slice(max(0, x0 - radius), x0 + radius + 1)
    weights = img[rows, cols]
    gy, gx = np.mgrid[rows, cols] + 0.5
    return np.array(((weights * gx).sum(), (weights * gy).sum())) / weights.sum()


def _distort_with_blender(bpy, tmp_path, clip, image):
    """Run `image` (H x W, top row first) through a Movie Distortion node set to Distort."""
    scene = bpy.context.scene
    rgba = np.dstack([image, image, image, np.ones_like(image)])[::-1].astype(np.float32)  # Blender: bottom row first
    source = bpy.data.images.new("blobs", W, H, float_buffer=True)
    source.colorspace_settings.name = 'Non-Color'
    source.pixels.foreach_set(rgba.ravel())
    tree = bpy.data.node_groups.new("Distort", "CompositorNodeTree")
    tree.interface.new_socket("Image", in_out='OUTPUT', socket_type='NodeSocketColor')
    scene.compositing_node_group = tree
    node = tree.nodes.new("CompositorNodeMovieDistortion")
    node.clip = clip
    node.inputs["Type"].default_value = 'Distort'
    image_node = tree.nodes.new("CompositorNodeImage")
    image_node.image = source
    output = tree.nodes.new("NodeGroupOutput")
    tree.links.new(image_node.outputs["Image"], node.inputs["Image"])
    tree.links.new(node.outputs["Image"], output.inputs[0])
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    render = scene.render
    render.engine = 'BLENDER_WORKBENCH'
    render.resolution_x, render.resolution_y, render.resolution_percentage = W, H, 100
    render.use_compositing = True
    scene.view_settings.view_transform = 'Standard'
    render.image_settings.file_format = 'OPEN_EXR'
    render.filepath = str(tmp_path / "distorted.exr")
    bpy.ops.render.render(write_still=True)
    result = bpy.data.images.load(str(tmp_path / "distorted.exr"))
    return np.array(result.pixels[:], dtype=float).reshape(H, W, 4)[::-1, :, 0]


@pytest.mark.parametrize("model", list(MODELS))
def test_core_distortion_matches_blenders_movie_distortion_node(blender, tmp_path, model):
    import cv2
    bpy = blender
    for frame in (1, 2):
        cv2.imwrite(str(tmp_path / f"clip_{frame:04d}.png"), np.zeros((H, W, 3), np.uint8))
    clip = bpy.data.movieclips.load(str(tmp_path / "clip_0001.png"))
    tracking_camera = clip.tracking.camera
    tracking_camera.distortion_model = model
    for key, value in MODELS[model].items():
        setattr(tracking_camera, key, value)
    tracking_camera.focal_length_pixels = FOCAL
    tracking_camera.principal_point_pixels = (150.0, 96.0)  # off centre; Blender's origin is bottom-left
    principal = np.array((150.0, H - 96.0))
    distorted = Intrinsics(W, H, FOCAL, *principal, distortion=_core_distortion(model, MODELS[model]))
    linear = Intrinsics(W, H, FOCAL, *principal)

    gx, gy = np.meshgrid(np.linspace(35, W - 35, 6), np.linspace(28, H - 28, 4))
    grid = np.column_stack((gx.ravel(), gy.ravel())) + (3.3, -1.7)  # apart from each other and the centre
    centres = np.vstack((principal, grid))
    expected = distorted.to_pixels(linear.to_normalized(centres))
    assert np.abs(expected - centres).max() > 2.0  # the lens visibly bends the image

    image = _distort_with_blender(bpy, tmp_path, clip, _blob_image(centres))
    found = np.array([_centroid(image, p) for p in expected])
    canvas_offset = found[0] - principal
    assert np.abs(canvas_offset).max() < 6.0
    np.testing.assert_allclose(found[1:] - canvas_offset, expected[1:], atol=0.15)
