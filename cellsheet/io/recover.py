"""Files left by a killed writer, and ``cellsheet recover RUN.h5 [-o CLEAN.h5]``.

A writer that ends without closing its file (SIGKILL, a crash, a failed write) leaves the
file's status flags set in its superblock: HDF5 then opens the file only in SWMR read mode
(``h5py.File(path, "r", libver="latest", swmr=True)``, which every cellsheet reader uses),
and everything else (plain ``h5py.File(path, "r")``, h5dump, HDFView) refuses it with "file is
already open for write (may use <h5clear file> to clear file consistency flags)".
``recover`` reads such a file in SWMR mode and copies every group, dataset and attribute into
a new, closed file; the original is never modified.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import OutputError
from .integrity import SIGNATURE, check_readable, live_writer

# superblock v2/v3, byte 11: bit 0 "open for writing", bit 2 "open for SWMR writing"
_OPEN_FLAGS = 0b101


def left_open(path) -> bool:
    """Whether ``path`` is an HDF5 file whose writer did not close it (its status flags are
    set) and no live writer holds it now."""
    try:
        with open(path, "rb") as f:
            head = f.read(12)
    except OSError:
        return False
    if len(head) < 12 or not head.startswith(SIGNATURE) or head[8] not in (2, 3):
        return False
    return bool(head[11] & _OPEN_FLAGS) and live_writer(path) is None


def recover_hint(path) -> str:
    """What to tell a user about a file ``left_open``."""
    return (f"{path} was left open by a writer that did not close it: plain h5py, h5dump and "
            f"HDFView refuse it (cellsheet reads it); cellsheet recover {path} writes a copy "
            "they open")


def default_target(path) -> Path:
    p = Path(path)
    return p.with_name(f"{p.stem}.recovered{p.suffix or '.h5'}")


def copy_file(src_path, dst_path) -> None:
    """Every attribute of ``/`` and every group and dataset (with their attributes) of
    ``src_path``, read in SWMR mode, into the new file ``dst_path``, closed when done."""
    import h5py

    with h5py.File(src_path, "r", libver="latest", swmr=True) as src, \
            h5py.File(dst_path, "w", libver="latest") as dst:
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        for name in src:
            src.copy(src[name], dst, name=name)


def recover(path, out=None, *, overwrite: bool = False) -> Path:
    """Write a clean copy of the output file ``path`` (default ``RUN.recovered.h5`` beside
    it) that any HDF5 tool opens; returns its path. ``path`` is only read."""
    import h5py

    src = Path(path)
    if not src.is_file():
        raise OutputError(f"cannot recover {src}: no such file")
    dst = default_target(src) if out is None or str(out).strip() == "" else Path(out)
    if dst.is_dir():
        raise OutputError(f"-o {dst} is a directory; give the file to write")
    try:
        if dst.exists() and os.path.samefile(src, dst):
            raise OutputError(f"cannot recover {src} onto itself: give another -o (the "
                              "original is never modified)")
    except OSError:
        pass
    if dst.exists() and not overwrite:
        raise OutputError(f"{dst} exists (use --overwrite to replace it)")
    pid = live_writer(src)
    if pid is not None:
        raise OutputError(f"{src} is being written by process {pid}: recover it once that "
                          "run has ended")
    check_readable(src, "cannot recover")
    tmp = dst.with_name(dst.name + ".part")
    try:
        dst.parent.mkdir(parents=True, exist_ok=True)
        copy_file(src, tmp)
        with h5py.File(tmp, "r") as check:  # what any HDF5 tool will be asked to do
            if "frames" not in check or "cells" not in check:
                raise OutputError(f"{src} is not a cellsheet output file")
        os.replace(tmp, dst)
    except OSError as exc:
        raise OutputError(f"cannot recover {src}: {getattr(exc, 'strerror', None) or exc}") \
            from None
    finally:
        if tmp.exists():
            tmp.unlink()
    return dst
