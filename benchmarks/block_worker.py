"""A benchmark subprocess stepped block by block (``bench_threads.py``, ``bench_scaling.py``).

The subprocess builds and warms up, prints one JSON line when it is ready, then answers each
line it reads from stdin with one JSON line (a block timed), and may print a last one when
stdin closes (its summary). Running several such workers one block at a time interleaves
their blocks, so that a change of a shared machine's load hits each of them alike.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys


class BlockWorker:
    def __init__(self, script: str, args: list[str], env: dict | None = None):
        self.proc = subprocess.Popen(
            [sys.executable, script, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            text=True, env={**os.environ, "PYTHONWARNINGS": "ignore", **(env or {})})
        self.args = args

    def _died(self) -> RuntimeError:
        return RuntimeError(f"worker {self.args} exited with {self.proc.wait()}")

    def read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise self._died()
        return json.loads(line)

    def block(self, line: str = "1") -> dict:
        """Send one line (a block to run) and read the answer."""
        try:
            self.proc.stdin.write(f"{line}\n")
            self.proc.stdin.flush()
        except BrokenPipeError:  # it died between blocks: say how
            raise self._died() from None
        return self.read()

    def close(self) -> dict | None:
        """Close stdin; the worker's last JSON line if it printed one, then wait for it."""
        self.proc.stdin.close()
        line = self.proc.stdout.readline()
        if self.proc.wait():
            raise self._died()
        return json.loads(line) if line else None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
