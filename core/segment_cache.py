"""The mask cache: one PNG per frame in a folder, written so that no failure leaves a mess.

Every file is written to a temporary name and moved into place with os.replace (atomic on one
file system), so a crash never leaves a half-written PNG. A run writes into a staging folder
first; `commit()` moves the finished frames in, `discard()` drops them, so a run that fails
overwrites nothing that was there before.
"""

import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError

KEYS_FOLDER = "keys"  # the artist-checked masks (first frame, corrections)


def write_png_atomic(path, mask):
    """Write a bool or uint8 mask as an 8-bit PNG (255 subject, 0 background), atomically."""
    path = Path(path)
    image = np.where(np.asarray(mask) > 0, 255, 0).astype(np.uint8) if np.asarray(mask).dtype == bool \
        else np.asarray(mask, np.uint8)
    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise InputError(f"cannot encode the mask for {path}")
    handle, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(data.tobytes())
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def read_mask(path, shape=None):
    """A mask PNG as bool (any non-zero is subject); InputError if unreadable or the wrong size."""
    image = cv2.imread(os.fspath(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputError(f"cannot read the mask {path}")
    if shape is not None and image.shape != tuple(shape[:2]):
        raise InputError(f"the mask {path} is {image.shape[1]}x{image.shape[0]}, "
                         f"the frames are {shape[1]}x{shape[0]}")
    return image > 127


class MaskCache:
    """A folder of `<name>.png` masks; a run stages its masks and commits them at the end."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self._staging = None
        self._staged = []

    def path(self, name, keys=False):
        return (self.folder / KEYS_FOLDER if keys else self.folder) / f"{name}.png"

    def has(self, name, keys=False):
        return self.path(name, keys).is_file()

    def read(self, name, shape=None, keys=False):
        return read_mask(self.path(name, keys), shape)

    def key_names(self):
        folder = self.folder / KEYS_FOLDER
        return sorted(p.stem for p in folder.glob("*.png")) if folder.is_dir() else []

    def begin(self):
        """Start a run: staged files live in a hidden folder inside the cache until commit."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self._staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=self.folder))
        self._staged = []

    def stage(self, name, mask, keys=False, subfolder=None):
        """Write one mask into the staging folder (flat memory: nothing is kept in RAM)."""
        relative = Path(KEYS_FOLDER if keys else (subfolder or "")) / f"{name}.png"
        target = self._staging / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        write_png_atomic(target, mask)
        self._staged.append(relative)

    def commit(self):
        """Move every staged mask into the cache (each move atomic) and drop the staging folder."""
        for relative in self._staged:
            destination = self.folder / relative
            destination.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self._staging / relative, destination)
        self.discard()
        return len(self._staged)

    def discard(self):
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None
