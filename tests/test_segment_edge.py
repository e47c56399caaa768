"""The finer edge's filtered cut (core/segment_edge), on a DAVIS dog frame and its ground truth."""

import cv2
import numpy as np
import pytest

from contour_mocap.bench.segmentation import jaccard
from contour_mocap.core.segment_colour import fit_gmm
from contour_mocap.core.segment_edge import filtered_labels, gmm_log_likelihood

from conftest import data_path

BAND = 12  # px either side of the coarse edge the filtered cut may decide


@pytest.fixture(scope="module")
def dog_frame():
    """DAVIS `dog` frame 20 (BGR) and its ground-truth subject (bool)."""
    image = cv2.imread(str(data_path("davis2016_480p", "JPEGImages", "480p", "dog", "00020.jpg")))
    truth = cv2.imread(str(data_path("davis2016_480p", "Annotations", "480p", "dog", "00020.png")), cv2.IMREAD_GRAYSCALE) > 127
    return image, truth


def _disc(radius):
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1,) * 2)


def _regions(coarse):
    """Sure subject, sure background and signed distance (px, positive inside) around `coarse`."""
    inside = cv2.distanceTransform(coarse.astype(np.uint8), cv2.DIST_L2, 5)
    outside = cv2.distanceTransform((~coarse).astype(np.uint8), cv2.DIST_L2, 5)
    return inside > BAND, outside > BAND, inside - outside


def test_the_gmm_density_is_opencv_ems(dog_frame):
    """The density the filtered cut reads is the one cv2.ml.EM gives for the same mixture
    (trained on the dog's own pixels, then packed in cv2.grabCut's 1x65 layout)."""
    image, truth = dog_frame
    pixels = image[truth][::7].astype(np.float32)
    em = cv2.ml.EM_create()
    em.setClustersNumber(5)
    em.setCovarianceMatrixType(cv2.ml.EM_COV_MAT_GENERIC)
    em.trainEM(pixels)
    model = np.concatenate([em.getWeights().ravel(), em.getMeans().ravel(), np.array(em.getCovs()).ravel()])[None, :]
    probe = image[::37, ::41].reshape(-1, 3)
    expected = np.array([em.predict2(p[None, :].astype(np.float32))[0][0] for p in probe])
    np.testing.assert_allclose(gmm_log_likelihood(model, probe), expected, rtol=1e-5, atol=1e-4)


def test_where_colours_say_nothing_the_coarse_edge_holds(dog_frame):
    """With one GMM for both sides the log-odds are 0 and only the pull towards the coarse cut's
    side is left: the filtered cut gives the coarse edge back, moved at most a few pixels to
    where the frame's own edges are (measured: 442 pixels of 27,165 change, none further than
    3 px from the edge, J 0.984)."""
    image, truth = dog_frame
    sure_subject, sure_background, signed = _regions(truth)
    same = fit_gmm(image[truth])
    labels = filtered_labels(image, image, sure_subject, sure_background, signed, same, same,
                             radius=5, hold=3.0, hold_px=5.0)
    assert np.abs(signed[labels != truth]).max() <= 4
    assert jaccard(labels, truth) > 0.97


def test_the_colours_move_a_wrong_edge_towards_the_dog(dog_frame):
    """A coarse edge 6 px out over the grass (as the working scale's 3 px grid leaves it) comes
    back towards the dog's own edge under the dog's and the grass's colour models (measured: J
    0.836 -> 0.934)."""
    image, truth = dog_frame
    coarse = cv2.dilate(truth.astype(np.uint8), _disc(6)) > 0
    sure_subject, sure_background, signed = _regions(coarse)
    subject_gmm = fit_gmm(image[cv2.erode(truth.astype(np.uint8), _disc(4)) > 0])
    background_gmm = fit_gmm(image[sure_background])
    labels = filtered_labels(image, image, sure_subject, sure_background, signed, subject_gmm,
                             background_gmm, radius=5, hold=3.0, hold_px=5.0)
    assert jaccard(labels, truth) > jaccard(coarse, truth) + 0.03, (jaccard(labels, truth), jaccard(coarse, truth))
