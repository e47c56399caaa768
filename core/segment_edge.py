"""The finer edge cut by filtering: colour log-odds smoothed along the image's own edges.

The finer cut (docs/segmentation.md, steps 16 and 20) only moves the working-scale cut's edge
within a narrow band, where what a graph cut adds is smoothness along image edges. A guided
filter gives that in linear time (cost-volume filtering, Hosni et al. 2013: a binary labelling's
cost filtered with the image as the guide, then each pixel takes the cheaper label): the
subject-against-background log-odds of the two colour GMMs, plus a pull towards the coarse
cut's side that colours have to overcome, filtered over a small window whose weights follow
the frame's edges. Its sign is the label. It is about four times faster than `cv2.grabCut` on
the same band, and the pull keeps grass the colour of a golden coat out (without it DAVIS
`dog` fell 0.903 -> 0.86). Its masks score higher J, but their outlines are ragged and leg
gaps close, and the tracker does worse on them, so it is an option (`refine_cut="filter"`).
"""

import cv2
import numpy as np

CLIP = 4.0           # log-odds a pixel's term is clipped to: one odd pixel does not outvote its window
FLAT = 1e-4 * 255 ** 2  # the guided filter's epsilon (squared BGR levels): variation below it is flat


def gmm_log_likelihood(model, pixels):
    """Per pixel log density of the colour GMM `model` (cv2.grabCut's 1x65 layout: 5 weights,
    5 means, 5 3x3 covariances) at `pixels` (N x 3); components of weight 0 are left out, as
    GrabCut leaves them."""
    values = model.ravel()
    used = values[:5] > 0
    weights = values[:5][used]
    means = values[5:20].reshape(5, 3)[used]
    lowers = np.linalg.cholesky(values[20:65].reshape(5, 3, 3)[used])
    # One product whitens the pixels for every component at once (W_k x - W_k mean_k), laid out
    # component by component so that the sums over components are row-wise, which numpy does fast.
    whitening = np.linalg.inv(lowers)
    offsets = np.einsum("kij,kj->ki", whitening, means).reshape(-1, 1)
    stacked = np.concatenate(list(whitening), axis=0)
    white = stacked.astype(np.float32) @ np.asarray(pixels, np.float32).reshape(-1, 3).T - offsets.astype(np.float32)
    squared = np.square(white).reshape(len(weights), 3, -1).sum(axis=1)
    constants = np.log(weights) - np.log(np.diagonal(lowers, axis1=1, axis2=2)).sum(axis=1) - 1.5 * np.log(2 * np.pi)
    terms = constants.astype(np.float32)[:, None] - 0.5 * squared
    top = terms.max(axis=0)
    return top + np.log(np.exp(terms - top).sum(axis=0))


def filtered_labels(image, features, sure_subject, sure_background, signed_distance,
                    subject_gmm, background_gmm, radius, hold, hold_px):
    """The subject (bool) of a crop: `sure_*` (bool) as given, every other pixel by the sign of
    its filtered cost.

    `image` (BGR uint8) guides the filter; `features` is what the GMMs model. A pixel's cost is
    its log-odds (subject GMM against background GMM) plus `hold` times its signed distance to
    the coarse edge (`signed_distance`, px, positive inside) over `hold_px`, clipped to +-1: near
    the coarse edge the colours decide, further from it they must be clearly on the other side.
    """
    probable = ~sure_subject & ~sure_background
    cost = np.where(sure_subject, CLIP, -CLIP).astype(np.float32)
    shown = features[probable]
    odds = gmm_log_likelihood(subject_gmm, shown) - gmm_log_likelihood(background_gmm, shown)
    pull = hold * np.clip(signed_distance[probable] / hold_px, -1.0, 1.0)
    cost[probable] = np.clip(odds + pull, -CLIP, CLIP)
    filtered = cv2.ximgproc.guidedFilter(image, cost, radius, FLAT)
    return sure_subject | (~sure_background & (filtered > 0))
