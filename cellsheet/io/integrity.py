"""Checks that an output file can be read at all, made before HDF5 is asked to read it.

A truncated file hangs HDF5's reader in SWMR mode: it takes every failed checksum for a
write in progress and retries, for minutes. Without SWMR it notices at once that the file
is shorter than its superblock says; with SWMR (the mode every reader here uses, so that a
file can be read while it is written) it does not look. A file shorter than its superblock
says is not always cut off, though: a write that failed for lack of space leaves space
reserved that was never written, and everything flushed before is intact. So such a file
(when no live writer holds it) is probed once, with HDF5 told to read each piece of metadata
once only: metadata that are gone fail at once, and the file is refused with one line.
"""

from __future__ import annotations

import numbers
import os
import socket
import struct
from pathlib import Path

from ..errors import OutputError

SIGNATURE = b"\x89HDF\r\n\x1a\n"


def stored_end(path) -> int | None:
    """The end-of-file address the superblock of ``path`` records (None when unknown:
    not an HDF5 file at offset 0, a superblock version this does not read)."""
    with open(path, "rb") as f:
        head = f.read(96)
    if not head.startswith(SIGNATURE) or len(head) < 16:
        return None
    version = head[8]
    if version in (2, 3):
        size, first = head[9], 12  # base, extension, end of file, root
    elif version in (0, 1):
        size, first = head[13], 24 if version == 0 else 28  # base, free space, end of file
    else:
        return None
    fmt = {4: "<I", 8: "<Q"}.get(size)
    if fmt is None or len(head) < first + 3 * size:
        return None
    base, _, end = (struct.unpack_from(fmt, head, first + k * size)[0] for k in range(3))
    undefined = (1 << (8 * size)) - 1
    if end == undefined or base == undefined:
        return None
    return base + end


def live_writer(path) -> int | None:
    """The pid of another process on this host that holds the file's lock, else None."""
    from .lock import read_holder

    holder = read_holder(path)
    pid = holder.get("pid")
    if not isinstance(pid, int) or pid == os.getpid() or \
            holder.get("host") != socket.gethostname():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:  # alive, another user's
        return pid
    return pid


def truncation(path) -> str | None:
    """Why ``path`` is a truncated HDF5 file ("holds 4000 of its 1517923 bytes"), or None."""
    try:
        end = stored_end(path)
        size = os.path.getsize(path)
    except OSError:
        return None  # the caller's own open reports it
    if end is None or size >= end or live_writer(path) is not None:
        return None
    problem = probe(path)
    if problem is None:  # space reserved but never written (a write that failed): readable
        return None
    return (f"it is truncated (it holds {size} of its {end} bytes, and metadata it needs "
            "are gone)")


_PROBE = """
import sys, h5py
def visit(name, obj):
    if isinstance(obj, h5py.Dataset) and obj.shape and obj.shape[0]:
        obj[-1]
with h5py.File(sys.argv[1], "r", libver="latest", swmr=True) as h5:
    dict(h5.attrs)
    h5.visititems(visit)
"""


def probe(path, timeout: float = 20.0) -> str | None:
    """Read every object header, attribute and the last row of every dataset of ``path``
    once; what fails, or None. With HDF5's metadata read attempts set to one (through its C
    API: h5py does not expose the setting); where that cannot be reached, in a child process
    that is given ``timeout`` seconds."""
    import h5py

    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_LATEST, h5py.h5f.LIBVER_LATEST)
    attempts = _read_attempts_setter()
    if attempts is None or attempts(fapl.id, 1) < 0:
        import subprocess
        import sys

        try:
            out = subprocess.run([sys.executable, "-c", _PROBE, str(path)], timeout=timeout,
                                 capture_output=True, text=True)
        except subprocess.TimeoutExpired:
            return f"its metadata could not be read within {timeout:g} s"
        return None if out.returncode == 0 else \
            (out.stderr.strip().splitlines() or ["unreadable"])[-1]
    try:
        fid = h5py.h5f.open(os.fsencode(path), h5py.h5f.ACC_RDONLY | h5py.h5f.ACC_SWMR_READ,
                            fapl=fapl)
        with h5py.File(fid) as h5:
            dict(h5.attrs)

            def visit(name, obj):
                if isinstance(obj, h5py.Dataset) and obj.shape and obj.shape[0]:
                    obj[-1]

            h5.visititems(visit)
    except Exception as exc:  # HDF5 reports missing metadata as OSError, RuntimeError, ...
        text = str(exc).splitlines()
        return text[0] if text else type(exc).__name__
    return None


def _read_attempts_setter():
    """HDF5's ``H5Pset_metadata_read_attempts`` from the library h5py uses, or None."""
    import ctypes
    import glob

    import h5py

    here = os.path.dirname(h5py.__file__)
    names = glob.glob(os.path.join(here, os.pardir, "h5py.libs", "libhdf5-*")) + \
        glob.glob(os.path.join(here, ".dylibs", "libhdf5*"))
    try:
        with open("/proc/self/maps") as maps:  # the copy already loaded, wherever it is
            names += sorted({line.split()[-1] for line in maps if "/libhdf5" in line
                             and "libhdf5_hl" not in line})
    except OSError:
        pass
    for name in names:
        try:
            fn = ctypes.CDLL(name).H5Pset_metadata_read_attempts
        except (OSError, AttributeError):
            continue
        fn.argtypes, fn.restype = [ctypes.c_int64, ctypes.c_uint], ctypes.c_int
        return fn
    return None


def metadata_problem(h5) -> str | None:
    """What is wrong with the run metadata of an open output file (the stored scene, the
    seed, the shapes of the checkpoint's slots), or None. A checkpoint slot of the wrong
    shape would fail only when the resumed run first writes into it, steps later."""
    scene = h5.attrs.get("scene")
    if scene is None:
        return "it has no stored scene"
    if not isinstance(scene, str):
        return f"its stored scene is {type(scene).__name__}, not text"
    seed = h5.attrs.get("seed")
    if seed is None:
        return "it has no stored seed"
    if not isinstance(seed, numbers.Integral) or isinstance(seed, bool) or \
            not 0 <= int(seed) < 2**63:
        shown = seed.tolist() if hasattr(seed, "tolist") else seed
        return f"its stored seed {shown!r} is not a whole number in [0, 2^63)"
    grp = h5.get("checkpoint")
    if grp is None:
        return None
    shapes = {"current": (2,)}
    for slot in ("slot0", "slot1"):
        shapes.update({f"{slot}/header": (4,), f"{slot}/digest": (32,), f"{slot}/rng": None})
    for name, shape in shapes.items():
        ds = grp.get(name)
        if ds is None or not hasattr(ds, "shape"):
            return f"its checkpoint has no dataset '{name}'"
        if (shape is not None and ds.shape != shape) or len(ds.shape) != 1 or \
                ds.dtype.kind not in "iu":
            want = f"({shape[0]},) integers" if shape else "a byte string"
            return (f"its checkpoint's '{name}' is {ds.dtype} of shape {ds.shape}, not "
                    f"{want}")
    return None


def check_readable(path, what: str = "cannot read", *, metadata: bool = False) -> None:
    """A one-line ``OutputError`` when ``path`` is a truncated HDF5 file, or (``metadata``)
    when its run metadata is unusable (``metadata_problem``)."""
    reason = truncation(path)
    if reason is None and metadata:
        import h5py

        try:
            with h5py.File(path, "r", libver="latest", swmr=True) as h5:
                reason = metadata_problem(h5)
        except (OSError, ValueError, TypeError, KeyError):
            return  # the caller's own read names it
    if reason:
        raise OutputError(f"{what} {Path(path)}: {reason}")
