"""What the subject and its surroundings look like, learned only from artist-checked frames.

Relearning colours from each propagated mask lets a small error feed itself (background that
leaked in becomes "subject colour"). The subject's model here is fitted on key frames only
(the first frame and the corrections), and kept while propagating.
"""

import cv2
import numpy as np

# k-means (GrabCut's own and ours) draws on OpenCV's global RNG: seeding it before each fit
# makes a frame's cut depend on its inputs only, so re-running from a correction reproduces the rest.
RNG_SEED = 0x5EED
_BINS = 32  # per BGR channel: 32768 colour bins
_SHIFT = 3  # 256 / 32
_SMOOTHING = 0.5       # bins: the Gaussian the counts are blurred with (neighbouring shades share)
_PRIOR_FRACTION = 0.065  # of the first key frame's pixels, spread over all bins of each histogram


def _bin_index(image):
    q = (image >> _SHIFT).astype(np.int32)
    return (q[..., 0] * _BINS + q[..., 1]) * _BINS + q[..., 2]


_COMPONENTS = 5           # cv2.grabCut's GMMs have 5 components
_RATIO_GAIN = 24.0        # feature levels per unit of log ratio (-5..5 spans most of 0..255)
_SAMPLES = 3000           # pixels a GMM is fitted on (enough for 5 colours, and fast)


def fit_gmm(pixels, seed=None):
    """A 5-component colour GMM in cv2.grabCut's layout (1x65 float64: weights, means, covariances).

    Fitted on a sample of the pixels with k-means, as GrabCut itself starts its models, but
    without GrabCut's pass over every pixel of the crop.
    """
    seed = RNG_SEED if seed is None else seed
    pixels = np.asarray(pixels, np.float32).reshape(-1, 3)
    if len(pixels) > _SAMPLES:
        pixels = pixels[np.random.default_rng(seed).choice(len(pixels), _SAMPLES, replace=False)]
    count = min(_COMPONENTS, len(pixels))
    cv2.setRNGSeed(seed)
    _, labels, _ = cv2.kmeans(pixels, count, None, (cv2.TERM_CRITERIA_MAX_ITER, 10, 0.0), 1,
                              cv2.KMEANS_PP_CENTERS)
    labels = labels.ravel()
    weights, means, covariances = np.zeros(_COMPONENTS), np.zeros((_COMPONENTS, 3)), np.zeros((_COMPONENTS, 3, 3))
    data = pixels.astype(np.float64)
    for k in range(count):
        members = data[labels == k]
        if len(members) == 0:
            continue
        weights[k] = len(members) / len(data)
        means[k] = members.mean(axis=0)
        centred = members - means[k]
        # Quantisation noise of 8-bit levels, added always: a flat component (a saturated
        # highlight, a clipped ratio) would otherwise be singular, which cv2.grabCut asserts on.
        covariances[k] = centred.T @ centred / len(members) + 0.1 * np.eye(3)
    return np.concatenate([weights, means.ravel(), covariances.ravel()])[None, :]


def _interior(mask, inset):
    """`mask` eroded by `inset` px, or `mask` itself when the erosion would leave nothing."""
    if inset < 1:
        return mask
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * inset + 1, 2 * inset + 1))
    inside = cv2.erode(mask.astype(np.uint8), disc) > 0
    return inside if inside.any() else mask


def _smoothed(counts):
    """Histogram counts blurred across neighbouring bins along each of the three colour axes."""
    size = 2 * int(np.ceil(2.5 * _SMOOTHING)) + 1
    kernel = cv2.getGaussianKernel(size, _SMOOTHING).astype(np.float32)
    cube = counts.reshape(_BINS, _BINS, _BINS).astype(np.float32)
    for axis in range(3):
        rows = np.ascontiguousarray(np.moveaxis(cube, axis, -1))
        blurred = cv2.sepFilter2D(rows.reshape(-1, _BINS), -1, kernel, np.ones((1, 1), np.float32),
                                  borderType=cv2.BORDER_CONSTANT)
        cube = np.moveaxis(blurred.reshape(rows.shape), -1, axis)
    return cube.reshape(-1).astype(np.float64)


class ColourModel:
    """A colour histogram ratio (subject vs background) and GrabCut's subject GMM, from key frames.

    Both pool every key frame learned: histogram counts add up, and the GMM (the 1x65 float64
    form cv2.grabCut takes as a frozen model) is fitted on subject pixels sampled from each key,
    so a correction adds the colours it shows without dropping those seen before.

    The histogram is fine (32 levels per channel: a golden coat and dry grass differ by a few
    levels) and its counts are blurred by half a bin, so a shade next to one the key frames showed
    counts too. Every bin of both histograms starts from the same small count (a fixed fraction
    of the first key frame's pixels); the subject has fewer pixels, so a colour no key frame
    showed (motion blur mixing coat and grass) leans mildly towards the subject.
    """

    def __init__(self, seed=RNG_SEED):
        self._seed = seed
        self._subject = np.zeros(_BINS ** 3)
        self._background = np.zeros(_BINS ** 3)
        self._prior = None  # count every bin starts from
        self.log_ratio_table = np.zeros(_BINS ** 3, np.float32)
        self._samples = []  # per key frame: subject pixels sampled, and their extra odds
        self.subject_gmm = None

    @property
    def empty(self):
        """True until a key frame has been learned."""
        return not self._samples

    def learn(self, image, mask, odds=None, inset=0):
        """Add one artist-checked frame (BGR uint8, bool mask of the same size); `odds` is
        the extra per-pixel evidence its features carry (see `features`). With `inset` (px)
        the subject's colours come only from deeper than that inside the mask (all of it if
        nothing is that deep); the background's from everything outside it."""
        inside = _interior(mask, inset)
        bins = _bin_index(image)
        self._subject += np.bincount(bins[inside], minlength=_BINS ** 3)
        self._background += np.bincount(bins[~mask], minlength=_BINS ** 3)
        if self._prior is None:
            self._prior = _PRIOR_FRACTION * mask.size / _BINS ** 3
        subject = _smoothed(self._subject) + self._prior
        background = _smoothed(self._background) + self._prior
        ratio = np.log(subject / subject.sum()) - np.log(background / background.sum())
        self.log_ratio_table = ratio.astype(np.float32)
        pixels = image[inside]
        extra = np.zeros(len(pixels), np.float32) if odds is None else odds[inside]
        rng = np.random.default_rng(self._seed + len(self._samples))
        if len(pixels) > _SAMPLES:
            chosen = rng.choice(len(pixels), _SAMPLES, replace=False)
            pixels, extra = pixels[chosen], extra[chosen]
        self._samples.append((pixels, extra))
        pool = np.concatenate([p for p, _ in self._samples])[:, None, :]  # features of every key's
        pool_odds = np.concatenate([e for _, e in self._samples])[:, None]  # samples under the ratio as it is now
        self.subject_gmm = fit_gmm(self.features(pool, pool_odds), seed=self._seed)

    def features(self, image, odds=None):
        """The image as GrabCut sees it: lightness, the key frames' log ratio, blue-yellow.

        cv2.grabCut takes 8-bit three-channel images and models them with its own GMMs; giving it
        the histogram's verdict as a channel lets both its GMMs and its edge weights use what the
        key frames say about colour, which 5 Gaussians on BGR cannot express. `odds` (log-odds
        per pixel: how unlike the clip's background plate it is) adds to that channel.
        """
        lab = cv2.cvtColor(image, cv2.COLOR_BGR2LAB)
        ratio = np.clip(self.evidence(image, odds) * _RATIO_GAIN + 128, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(np.dstack([lab[..., 0], ratio, lab[..., 2]]))

    def log_ratio(self, image):
        """Per pixel log p(colour | subject) - log p(colour | background)."""
        return self.log_ratio_table[_bin_index(image)]

    def evidence(self, image, odds=None):
        """Per pixel subject log-odds: the log ratio plus `odds` (the background plate's, or None).
        The cut's feature image and relocation both read this."""
        return self.log_ratio(image) if odds is None else self.log_ratio(image) + odds
