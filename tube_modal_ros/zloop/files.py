"""Where a scan requested over the graph may read its sample and write its images.

A node serves whoever is on its domain: a request's paths are confined to the folders the
node was given (``scan.sample_root``, ``scan.out_root``), resolved with symbolic links
followed, and checked before the scan starts, so that a scan is never run to be lost at the
end and no path outside those folders is read, written or even tested for existence.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import ConfigError
from .samples import Sample, sample_from_spec

__all__ = ["IMAGE_FILES", "out_folder", "sample_under"]

IMAGE_FILES = ("scan.png", "scan.gwy")
BUILT_IN = ("grating", "terraces")


def _under(path: str, root: Path, what: str, parameter: str) -> Path:
    base = root.resolve()
    target = (base / path).resolve()
    if not target.is_relative_to(base):
        message = f"{what} {path!r} is outside {parameter} ({str(base)!r}); give a path under it"
        raise ConfigError(message)
    return target


def sample_under(spec: str, root: Path) -> Sample:
    """The sample of ``spec``: a built-in one (``grating``, ``terraces[:...]``) or a file
    under ``root`` (relative paths are relative to it)."""
    if spec.partition(":")[0] in BUILT_IN:
        return sample_from_spec(spec)
    return sample_from_spec(str(_under(spec, root, "sample file", "scan.sample_root")))


def out_folder(out_dir: str, root: Path) -> Path:
    """The folder for a scan's images, made now under ``root``; refused where it or an image
    file in it cannot be written."""
    folder = _under(out_dir, root, "out_dir", "scan.out_root")
    if folder.exists() and not folder.is_dir():
        message = f"out_dir {out_dir!r} is a file, not a folder"
        raise ConfigError(message)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        message = f"out_dir {out_dir!r} cannot be made: {exc.strerror}"
        raise ConfigError(message) from None
    for name in IMAGE_FILES:
        image = folder / name
        if image.exists() and not image.is_file():
            message = f"out_dir {out_dir!r} holds {name} that is not a file"
            raise ConfigError(message)
    if not os.access(folder, os.W_OK | os.X_OK):
        message = f"out_dir {out_dir!r} is not writable"
        raise ConfigError(message)
    return folder
