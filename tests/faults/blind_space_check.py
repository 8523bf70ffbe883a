"""Run ``cellsheet run ARGS...`` with the writer's free-space check blinded, so that a full
disk (or a file-size limit) is met by a failing write, as when another process fills the
disk between the check and the write."""

import sys

from cellsheet.cli import main
from cellsheet.io.hdf5 import FrameWriter

FrameWriter.ensure_space = lambda self, nbytes, step: None

if __name__ == "__main__":
    sys.exit(main(["run", *sys.argv[1:]]))
