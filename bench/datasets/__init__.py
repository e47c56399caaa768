"""Benchmark datasets, each a folder following bench/datasets/contract.py. `build` makes the
one a name asks for (cached: a folder that already holds dataset.json is reused)."""

import shutil
from pathlib import Path

from contour_mocap.core.errors import InputError

from .contract import META, VERSION, Dataset


def folder_name(name):
    """A dataset name as a folder name ('gltf:Fox.glb:Walk' -> 'gltf_Fox.glb_Walk')."""
    return name.replace(":", "_").replace("/", "_")


def build(name, cache, data_root, frames=None, size=(854, 480)):
    """Build (or reuse) dataset `name` under `cache` and open it.

    Names: `davis:<sequence>`, `gltf:<file.glb>:<action>` (a path, or a file under data_root),
    `demo`. `frames` and `size` apply to rendered datasets (DAVIS is cut by the caller); a
    cached folder is reused only if it was made with the same ones by builders of this
    `contract.VERSION`; an older one is deleted and rebuilt."""
    kind, _, rest = name.partition(":")
    suffix = ""
    if kind != "davis":
        suffix += "" if frames is None else f"@{frames}"
        suffix += "" if tuple(size) == (854, 480) else f"@{size[0]}x{size[1]}"
    out = Path(cache) / (folder_name(name) + suffix)
    if (out / META).is_file():
        cached = Dataset.open(out)
        if cached.meta.get("version") == VERSION:
            return cached
        shutil.rmtree(out)
    if kind == "davis" and rest:
        from . import davis
        davis.build(rest, out, data_root)
    elif kind == "gltf" and rest:
        from . import gltf
        file, _, action = rest.rpartition(":")
        if not file or not action:
            raise InputError(f"dataset {name!r}: expected gltf:<file.glb>:<action>")
        gltf.build(resolve_rig(file, data_root), action, out, frames, *size)
    elif name == "demo":
        from . import demo
        demo.build(out, frames, *size)
    else:
        raise InputError(f"unknown dataset {name!r}: expected davis:<sequence>, gltf:<file.glb>:<action> or demo")
    return Dataset.open(out)


def resolve_rig(file, data_root):
    """A rig path as given, or found by file name anywhere under data_root."""
    path = Path(file)
    if path.is_file():
        return path
    matches = sorted(Path(data_root).glob(f"*/{path.name}"))
    if not matches:
        raise InputError(f"no rig file {file!r} (nor under {data_root})")
    return matches[0]
