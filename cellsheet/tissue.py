"""The tissue: struct of arrays, one row per live cell, stable ids.

Rows move (removal compacts the rows that remain, keeping their order; division appends);
ids never change. A ``Cell`` is a
flyweight ``(tissue, id)`` that looks its row up on each access, for scripts, events and tests.
Hooks never loop over cells: they read and return whole arrays.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

# Columns the Voronoi geometry is built from: assigning one invalidates it.
GEOMETRY_COLUMNS = frozenset({"position", "id"})

# name -> (trailing shape, dtype, default fill). Rules may add more with Tissue.add_column.
CORE_COLUMNS: dict[str, tuple[tuple[int, ...], type, float]] = {
    "id": ((), np.int64, -1),
    "parent": ((), np.int64, -1),
    "birth_time": ((), np.float64, 0.0),
    "position": ((2,), np.float64, 0.0),
    "velocity": ((2,), np.float64, 0.0),
    "motility": ((2,), np.float64, 0.0),
    "area": ((), np.float64, np.nan),
}


def _column(name: str) -> property:
    def get(self):
        return self[name]

    def put(self, value):
        self[name] = value

    return property(get, put, doc=f"the '{name}' column (a view)")


class Tissue:
    """Every live cell's state as contiguous numpy arrays (views of a growable buffer)."""

    def __init__(self, positions: np.ndarray, capacity: int | None = None):
        positions = np.asarray(positions, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError("positions must have shape (N, 2)")
        n = len(positions)
        self._n = n
        self._cap = max(capacity or 0, 2 * n, 16)
        self._cols: dict[str, np.ndarray] = {}
        self._defaults: dict[str, float] = {}
        for name, (shape, dtype, default) in CORE_COLUMNS.items():
            self.add_column(name, shape, dtype, default)
        self._cols["id"][:n] = np.arange(n)
        self._cols["position"][:n] = positions
        self._next_id = n
        # the geometry's cache key: bumped by every assignment to positions or ids (below),
        # by division and removal, and by ``touch()`` after writing into a column in place
        self.version = 0

    # -- columns ---------------------------------------------------------------------------
    def add_column(self, name: str, shape: tuple[int, ...] = (), dtype=np.float64,
                   default: float = 0.0) -> np.ndarray:
        """Add a per-cell property (idempotent). Daughters copy their mother's value."""
        if name in self._cols:
            return self[name]
        buf = np.empty((self._cap, *shape), dtype=dtype)
        buf[...] = default
        self._cols[name] = buf
        self._defaults[name] = default
        return self[name]

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(self._cols)

    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name][: self._n]

    def __setitem__(self, name: str, value) -> None:
        self._cols[name][: self._n] = value
        if name in GEOMETRY_COLUMNS:  # the geometry of the old positions is stale now
            self.version += 1

    def __contains__(self, name: str) -> bool:
        return name in self._cols

    def __len__(self) -> int:
        return self._n

    # convenient named views. Assignment writes into the column (``t.position += v * dt``,
    # ``t.position = x``) and, for positions and ids, invalidates the geometry. Writing into
    # a view in place (``t.position[k] = p``, ``x = t.position; x += d``) cannot be seen:
    # call ``touch()`` after it (the scheduler does after every integrator step).
    position = _column("position")
    velocity = _column("velocity")
    motility = _column("motility")
    area = _column("area")
    ids = _column("id")

    @property
    def next_id(self) -> int:
        return self._next_id

    # -- membership ------------------------------------------------------------------------
    def _grow(self, need: int) -> None:
        if need <= self._cap:
            return
        cap = max(need, 2 * self._cap)
        for name, buf in self._cols.items():
            new = np.empty((cap, *buf.shape[1:]), dtype=buf.dtype)
            new[...] = self._defaults[name]
            new[: self._n] = buf[: self._n]
            self._cols[name] = new
        self._cap = cap

    def divide(self, mother_rows: np.ndarray, daughter_positions: np.ndarray,
               time: float) -> np.ndarray:
        """Append one daughter per mother row, copying every column; returns daughter rows."""
        mother_rows = np.asarray(mother_rows, dtype=np.int64)
        k = len(mother_rows)
        if k == 0:
            return mother_rows
        n0 = self._n
        self._grow(n0 + k)
        rows = np.arange(n0, n0 + k)
        for buf in self._cols.values():
            buf[rows] = buf[mother_rows]
        self._cols["position"][rows] = daughter_positions
        self._cols["id"][rows] = np.arange(self._next_id, self._next_id + k)
        self._cols["parent"][rows] = self._cols["id"][mother_rows]
        self._cols["birth_time"][rows] = time
        self._next_id += k
        self._n = n0 + k
        self.version += 1
        return rows

    def remove(self, rows: np.ndarray) -> None:
        """Remove cells by row; the others keep their ids and their relative order."""
        keep = np.ones(self._n, dtype=bool)
        keep[np.asarray(rows, dtype=np.int64)] = False
        m = int(keep.sum())
        for buf in self._cols.values():
            buf[:m] = buf[: self._n][keep]
        self._n = m
        self.version += 1

    def touch(self) -> None:
        """Mark positions as changed in place (invalidates the cached geometry)."""
        self.version += 1

    # -- lookups ---------------------------------------------------------------------------
    def rows_of(self, ids) -> np.ndarray:
        """Rows of the given ids (KeyError for an id that is not alive)."""
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        live = self["id"]
        order = np.argsort(live, kind="stable")
        pos = np.searchsorted(live[order], ids)
        pos = np.clip(pos, 0, max(len(live) - 1, 0))
        if len(live) == 0 or np.any(live[order][pos] != ids):
            missing = ids[(len(live) == 0) | (live[order][pos] != ids)]
            raise KeyError(f"no live cell with id {int(missing[0])}")
        return order[pos]

    @property
    def cells(self) -> "CellView":
        return CellView(self)

    def snapshot(self) -> dict[str, np.ndarray]:
        """A copy of every column (for checkpoints and tests)."""
        return {k: self[k].copy() for k in self._cols}


class Cell:
    """A view of one cell by its stable id; every attribute access reads the current row."""

    __slots__ = ("_tissue", "id")

    def __init__(self, tissue: Tissue, cell_id: int):
        self._tissue = tissue
        self.id = int(cell_id)

    @property
    def row(self) -> int:
        return int(self._tissue.rows_of(self.id)[0])

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._tissue:
            raise AttributeError(f"cells have no property '{name}'")
        value = self._tissue[name][self.row]
        return value.copy() if isinstance(value, np.ndarray) else value.item()

    def __repr__(self) -> str:
        p = self.position
        return f"Cell(id={self.id}, position=({p[0]:.3f}, {p[1]:.3f}), area={self.area:.3f})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Cell) and other._tissue is self._tissue and other.id == self.id

    def __hash__(self) -> int:
        return hash((id(self._tissue), self.id))


class CellView:
    """``tissue.cells[id]`` gives a Cell; iterating gives every live cell."""

    def __init__(self, tissue: Tissue):
        self._tissue = tissue

    def __getitem__(self, cell_id: int) -> Cell:
        self._tissue.rows_of(cell_id)  # raise KeyError early for dead ids
        return Cell(self._tissue, cell_id)

    def __iter__(self) -> Iterator[Cell]:
        return (Cell(self._tissue, i) for i in self._tissue["id"].tolist())

    def __len__(self) -> int:
        return len(self._tissue)
