"""Which cameras a fleet has, and where each one's images are.

A fleet is given either as a root folder, every subfolder of which is one
camera (:func:`discover_cameras`), or as a manifest file naming each camera's
folder or glob with optional per-camera config overrides
(:func:`load_manifest`)::

    root: /data/line3          # optional; relative entries resolve against it
                               # (default: the manifest's own folder)
    cameras:
      cam001: cam001/                        # a folder of images
      cam002:
        images: raw/cam002_*.png             # a glob
        overrides:                           # dotted config keys, as calib's config
          calibration.coefficients: 4

Folders, globs and roots are local paths or fsspec URLs (``file://``,
``s3://``, ``gs://``, ...); listing happens here, on the submitting machine,
through :func:`fsspec.core.url_to_fs`, and the workers read the same URLs.

A subfolder with no images of its own but folders inside is a **rig** (one
folder per camera of the rig); it is listed with ``kind="rig"`` and
calibrated once multi-camera rigs exist (:mod:`calib.fleet.tasks`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calib.errors import ConfigError, InputError

__all__ = ["CameraSpec", "ImageRef", "discover_cameras", "list_camera_images", "list_rig_images", "load_manifest"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".pnm")
"""File name endings (case-insensitive) taken as images; the same as :data:`calib.io.images.IMAGE_SUFFIXES`."""

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


@dataclass(frozen=True)
class CameraSpec:
    """One camera (or rig) of a fleet.

    Attributes
    ----------
    name : str
        The camera's name: its output folder is ``out/<name>``.  Letters,
        digits, ``_ . -``; not starting with ``.`` or ``-``.
    source : str
        Folder or glob of its images, a local path or an fsspec URL.
    overrides : dict
        Dotted config key -> value (``{"calibration.coefficients": 4}``),
        applied on top of the fleet's config.
    kind : {"camera", "rig"}
        A rig's `source` holds one folder per camera.
    """

    name: str
    source: str
    overrides: dict[str, Any] = field(default_factory=dict)
    kind: str = "camera"


@dataclass(frozen=True)
class ImageRef:
    """One image of a camera: its URL, file name, and what identifies its content.

    Attributes
    ----------
    url : str
        As fsspec reads it (local paths stay paths).
    name : str
        File name (unique within the camera).
    size : int
        Bytes.
    stamp : str
        Modification time or the store's ETag/checksum, whichever the file
        system gives; with `name` and `size` it is the content key of the
        resume hash (the bytes are not read for it).
    """

    url: str
    name: str
    size: int
    stamp: str


def _fs(url: str):
    from fsspec.core import url_to_fs

    return url_to_fs(url)


def _unstrip(fs, path: str, like: str) -> str:
    """`path` as fsspec returned it, with the protocol put back when `like` had one.

    A chained URL keeps its chain: under ``simplecache::s3://bucket/cams`` a
    file is ``simplecache::s3://bucket/cams/cam01/v1.png``, so the workers
    read it through the same chain (fsspec's listing returns the innermost
    file system's paths).

    Examples
    --------
    >>> from fsspec.core import url_to_fs
    >>> fs, _ = url_to_fs("simplecache::memory://cams")
    >>> _unstrip(fs, "/cams/cam01", "simplecache::memory://cams")
    'simplecache::memory:///cams/cam01'
    """
    if "://" in like and "://" not in path:
        path = fs.unstrip_protocol(path)
    if "::" in like and "::" not in path:
        path = like.rsplit("::", 1)[0] + "::" + path
    return path


def _follow(fs, entry: dict[str, Any]) -> dict[str, Any] | None:
    """`entry` with a symbolic link followed (fsspec gives links type "other"); None for a dangling link."""
    if not entry.get("islink") and entry.get("type") in ("file", "directory"):
        return entry
    dest = str(entry.get("destination") or entry["name"])
    if not dest.startswith("/") and "://" not in dest:
        dest = entry["name"].rsplit("/", 1)[0] + "/" + dest
    try:
        return {**fs.info(dest), "name": entry["name"]}
    except OSError:
        return None


def _ls(fs, path: str) -> list[dict[str, Any]]:
    """``fs.ls(path, detail=True)`` with symbolic links followed."""
    return [e for e in (_follow(fs, e) for e in fs.ls(path, detail=True)) if e is not None]


def _is_image(path: str) -> bool:
    name = path.rstrip("/").rsplit("/", 1)[-1]
    return not name.startswith(".") and name.lower().endswith(IMAGE_SUFFIXES)


def _stamp(info: dict[str, Any]) -> str:
    for key in ("ETag", "etag", "md5Hash", "crc32c", "checksum", "mtime", "LastModified", "last_modified", "updated",
                "created"):
        if info.get(key) is not None:
            return f"{key}={info[key]}"
    return ""


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def check_camera_name(name: Any, where: str) -> str:
    """`name` if it can name an output folder; ConfigError naming `where` otherwise."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError(f"{where}: camera name {name!r} cannot name a folder; use letters, digits, '_', '.', '-'")
    return name


def discover_cameras(root: str | Path) -> list[CameraSpec]:
    """Every subfolder of `root` is one camera (or a rig), in natural order of their names.

    Parameters
    ----------
    root : str or Path
        Local folder or fsspec URL.

    Returns
    -------
    list of CameraSpec
        Hidden folders (``.name``) are left out.

    Raises
    ------
    InputError
        ``root: no such folder``, or ``root: no camera folders in it``.
    """
    root = str(root)
    fs, path = _fs(root)
    try:
        if not fs.isdir(path):
            raise InputError(f"{root}: no such folder")
        entries = _ls(fs, path)
    except OSError as exc:
        raise InputError(f"{root}: cannot list the cameras ({exc})") from None
    specs = []
    for entry in sorted(entries, key=lambda e: _natural_key(e["name"].rstrip("/").rsplit("/", 1)[-1])):
        name = entry["name"].rstrip("/").rsplit("/", 1)[-1]
        if entry.get("type") != "directory" or name.startswith("."):
            continue
        inside = _ls(fs, entry["name"])
        has_images = any(e.get("type") == "file" and _is_image(e["name"]) for e in inside)
        has_folders = any(e.get("type") == "directory" for e in inside)
        kind = "rig" if has_folders and not has_images else "camera"
        specs.append(CameraSpec(check_camera_name(name, root), _unstrip(fs, entry["name"], root), kind=kind))
    if not specs:
        raise InputError(f"{root}: no camera folders in it (each subfolder is one camera)")
    return specs


def load_manifest(path: str | Path) -> list[CameraSpec]:
    """Read a fleet manifest (see the module docstring).

    Raises
    ------
    ConfigError
        ``fleet.yaml: cameras.cam002.images: ...`` naming the key that is
        wrong, a duplicate or unusable camera name, or an unknown key.
    InputError
        The file cannot be read.
    """
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"{path}: cannot read the manifest ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), dict) or not doc["cameras"]:
        raise ConfigError(f"{path}: cameras: expected a mapping of camera name -> folder or glob")
    for key in doc:
        if key not in ("root", "cameras"):
            raise ConfigError(f"{path}: {key}: unknown key; expected root, cameras")
    root = doc.get("root")
    if root is not None and not isinstance(root, str):
        raise ConfigError(f"{path}: root: expected a folder or URL; got {root!r}")
    base = root if root is not None else str(path.parent.resolve())
    specs = []
    for name, entry in doc["cameras"].items():
        where = f"{path}: cameras.{name}"
        check_camera_name(name, f"{path}: cameras")
        overrides: dict[str, Any] = {}
        if isinstance(entry, dict):
            for key in entry:
                if key not in ("images", "overrides"):
                    raise ConfigError(f"{where}.{key}: unknown key; expected images, overrides")
            source, overrides = entry.get("images"), entry.get("overrides") or {}
            if not isinstance(overrides, dict) or not all(isinstance(k, str) for k in overrides):
                raise ConfigError(f"{where}.overrides: expected a mapping of dotted config keys to values")
        else:
            source = entry
        if not isinstance(source, str) or not source:
            raise ConfigError(f"{where}{'.images' if isinstance(entry, dict) else ''}: "
                              f"expected a folder or glob of images; got {source!r}")
        specs.append(CameraSpec(name, _join(base, source), dict(overrides)))
    return specs


def _join(base: str, source: str) -> str:
    if "://" in source or source.startswith("/"):
        return source
    return base.rstrip("/") + "/" + source


def list_camera_images(spec: CameraSpec) -> list[ImageRef]:
    """The images of one camera: its folder's image files, or what its glob matches.

    Returns
    -------
    list of ImageRef
        In natural order of their names.

    Raises
    ------
    InputError
        ``cam002: raw/cam002_*.png: no images``, ``...: no such folder``, two
        images of the same file name (a glob over several folders).
    """
    fs, path = _fs(spec.source)
    try:
        if any(c in spec.source for c in "*?["):
            found = [_follow(fs, fs.info(p)) for p in fs.glob(path)]
            infos = [i for i in found if i is not None and i.get("type") == "file" and _is_image(i["name"])]
        elif fs.isdir(path):
            infos = [i for i in _ls(fs, path) if i.get("type") == "file" and _is_image(i["name"])]
        else:
            raise InputError(f"{spec.name}: {spec.source}: no such folder")
    except OSError as exc:
        raise InputError(f"{spec.name}: {spec.source}: cannot list the images ({exc})") from None
    if not infos:
        raise InputError(f"{spec.name}: {spec.source}: no images ({', '.join(s.lstrip('.') for s in IMAGE_SUFFIXES)})")
    refs = []
    seen: dict[str, str] = {}
    for info in infos:
        name = info["name"].rstrip("/").rsplit("/", 1)[-1]
        if name in seen:
            raise InputError(f"{spec.name}: {spec.source}: two images named {name} ({seen[name]} and {info['name']})")
        seen[name] = info["name"]
        refs.append(ImageRef(_unstrip(fs, info["name"], spec.source), name, int(info.get("size") or 0), _stamp(info)))
    return sorted(refs, key=lambda r: _natural_key(r.name))


def list_rig_images(spec: CameraSpec) -> list[ImageRef]:
    """The images of a rig: each camera folder's images, named ``<camera>/<file>``.

    Raises
    ------
    InputError
        ``rig1: ...: no such folder``, a camera folder without images, or no camera folders.
    """
    fs, path = _fs(spec.source)
    try:
        subs = sorted((e["name"] for e in _ls(fs, path) if e.get("type") == "directory"
                       and not e["name"].rstrip("/").rsplit("/", 1)[-1].startswith(".")),
                      key=lambda n: _natural_key(n.rstrip("/").rsplit("/", 1)[-1]))
    except OSError as exc:
        raise InputError(f"{spec.name}: {spec.source}: cannot list the rig's cameras ({exc})") from None
    if not subs:
        raise InputError(f"{spec.name}: {spec.source}: no camera folders in this rig")
    refs = []
    for sub in subs:
        cam = sub.rstrip("/").rsplit("/", 1)[-1]
        for r in list_camera_images(CameraSpec(f"{spec.name}/{cam}", _unstrip(fs, sub, spec.source))):
            refs.append(ImageRef(r.url, f"{cam}/{r.name}", r.size, r.stamp))
    return refs
