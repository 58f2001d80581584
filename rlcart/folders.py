"""Folders rlcart loads code from: the native kernel's build and JAX's compilation cache.

A shared library or a compiled XLA program loaded from a folder that another user can write
is their code running in this process. So every such folder is made with mode 0700 and,
before anything in it is read, checked: it and each folder above it must be owned by this
user or by root, it must not be writable by anyone else, and a folder above it may be
writable by others only with the sticky bit set (as /tmp is: there, no one can rename or
delete an entry they do not own). A folder that fails is refused with `UnsafeFolder`,
naming the folder, its owner and its mode; nothing in it is read.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


class UnsafeFolder(OSError):
    """A folder that others could write into, or that is not this user's."""


def user_cache_dir(name: str) -> str:
    """$XDG_CACHE_HOME/rlcart/`name`, or ~/.cache/rlcart/`name` when XDG_CACHE_HOME is unset."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "rlcart", name)


def _describe(path: Path, info: os.stat_result) -> str:
    return f"{str(path)!r} (owner uid {info.st_uid}, mode {stat.filemode(info.st_mode)})"


def _check(path: Path, info: os.stat_result, *, own: bool) -> None:
    """Refuse `path` unless it is a folder of this user's (or root's) that no one else can
    write; a folder above (`own=False`) may instead be others-writable and sticky."""
    uid = os.geteuid()
    if not stat.S_ISDIR(info.st_mode):
        raise UnsafeFolder(f"{_describe(path, info)} is not a folder")
    if info.st_uid != uid and (own or info.st_uid != 0):
        expected = f"uid {uid}" if own else f"uid {uid} or root"
        raise UnsafeFolder(f"{_describe(path, info)} is not owned by {expected}")
    others_write = info.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
    if others_write and (own or not info.st_mode & stat.S_ISVTX):
        raise UnsafeFolder(
            f"{_describe(path, info)} is writable by other users; expected no group or "
            "other write permission" + ("" if own else ", or the sticky bit (as /tmp)")
        )


def private_folder(path: str | os.PathLike) -> Path:
    """`path` (resolved), made with mode 0700 where missing (and its missing parents), once
    it and every folder above it pass the checks in this module's docstring; otherwise
    UnsafeFolder (or the OSError of a folder that cannot be made)."""
    path = Path(os.path.abspath(path))
    missing = []
    while not os.path.lexists(path):
        missing.append(path.name)
        path = path.parent
    path = Path(os.path.realpath(path))  # symlinks above the folder are judged by their target
    if missing:  # nothing is made inside a folder that fails
        for above in (path, *path.parents):
            _check(above, os.stat(above), own=False)
    for name in reversed(missing):
        path = path / name
        try:
            os.mkdir(path, 0o700)
            os.chmod(path, 0o700)  # whatever the umask
        except FileExistsError:  # made meanwhile, by this process's twin or by someone else
            pass
    path = Path(os.path.realpath(path))
    _check(path, os.stat(path), own=True)
    for above in path.parents:
        _check(above, os.stat(above), own=False)
    return path


def private_file_exists(path: Path) -> bool:
    """Whether `path` exists: True for a regular file of this user's that no one else can
    write, False when absent; UnsafeFolder for anything else (not to be loaded)."""
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(info.st_mode) or info.st_uid != os.geteuid():
        raise UnsafeFolder(f"{_describe(path, info)} is not a regular file owned by this user")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeFolder(f"{_describe(path, info)} is writable by other users")
    return True
