"""Frames of a clip streamed one at a time from a folder of images or a video file.

Segmentation walks a whole clip; holding every frame would make memory grow with clip length,
so a FrameSource only lists the frames up front and decodes each one when it is reached.
"""

import os
from pathlib import Path

import cv2

from .errors import InputError

IMAGE_EXTENSIONS = frozenset((".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp", ".exr"))


_REDUCED_COLOUR = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
                   8: cv2.IMREAD_REDUCED_COLOR_8}


def reduced(image, reduce):
    """The image at 1/`reduce` of its size (area-averaged), as a reduced JPEG decode gives it."""
    if reduce == 1:
        return image
    return cv2.resize(image, (image.shape[1] // reduce, image.shape[0] // reduce), interpolation=cv2.INTER_AREA)


class FrameSource:
    """The frames of a folder of images (sorted by name) or of a video file, in order.

    `names[i]` is the stem masks of frame i are named after: the image's stem for a folder,
    `%05d` of the frame number for a video.
    """

    def __init__(self, path):
        self.path = Path(path)
        if self.path.is_dir():
            files = sorted(
                p for p in self.path.iterdir()
                if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".")
            )
            self._files = files
            self.names = [p.stem for p in files]
        elif self.path.is_file():
            self._files = None
            capture = cv2.VideoCapture(str(self.path))
            count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
            capture.release()
            self.names = [f"{i:05d}" for i in range(max(count, 0))]
        else:
            raise InputError(f"frames not found: {self.path} is neither a folder of images nor a video file")
        if not self.names:
            raise InputError(f"no frames in {self.path} (expected images {sorted(IMAGE_EXTENSIONS)} or a video)")

    def __len__(self):
        return len(self.names)

    def frames(self, start=0, end=None, reduce=1):
        """Yield (index, name, BGR uint8 image) for frames start..end inclusive, one at a time;
        with `reduce` 2, 4 or 8 at that fraction of the size (image files decode it directly,
        which is cheaper than a full decode; video frames are resized)."""
        last = len(self) - 1 if end is None else min(end, len(self) - 1)
        if start < 0 or start > last:
            raise InputError(f"frame range {start}..{end} is outside the clip's frames 0..{len(self) - 1}")
        if self._files is not None:
            for index in range(start, last + 1):
                yield index, self.names[index], self.read(index, reduce)
            return
        capture = cv2.VideoCapture(str(self.path))
        try:
            capture.set(cv2.CAP_PROP_POS_FRAMES, start)
            for index in range(start, last + 1):
                ok, image = capture.read()
                if not ok:
                    if index == start:
                        raise InputError(f"cannot read frame {index} of the video {self.path}")
                    return  # container frame counts can overstate by a frame or two
                yield index, self.names[index], reduced(image, reduce)
        finally:
            capture.release()

    def read(self, index, reduce=1):
        """One frame as a BGR uint8 image (at 1/`reduce` of its size, see `frames`); a file that
        does not decode is an InputError naming it."""
        if self._files is None:
            for _, _, image in self.frames(index, index, reduce):
                return image
            raise InputError(f"cannot read frame {index} of the video {self.path}")
        path = self._files[index]
        image = cv2.imread(os.fspath(path), _REDUCED_COLOUR[reduce])
        if image is None:
            raise InputError(f"cannot read frame {index}: {path} is not a readable image")
        return image
