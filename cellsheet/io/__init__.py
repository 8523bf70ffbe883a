"""Output: the HDF5 frame writer (an observer) and its reader."""

from .hdf5 import Frame, FrameWriter, open_run

__all__ = ["FrameWriter", "open_run", "Frame"]
