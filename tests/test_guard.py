"""The step guard (cellsheet/guard.py): which step, which cell, which cause."""

from __future__ import annotations

import numpy as np
import pytest

from cellsheet.errors import NumericalInstabilityError
from cellsheet.guard import check_step

from conftest import tissue_at

H = 20.0


def moved(before, shifts):
    t = tissue_at(before + shifts)
    return t


@pytest.mark.parametrize("factor, trips", [(0.99, False), (1.01, True)])
def test_a_jump_is_measured_against_the_cells_own_limit(factor, trips):
    before = np.array([[1.0, 1.0], [5.0, 5.0], [9.0, 9.0]])
    area = np.array([4.0, 9.0, 16.0])
    limit = 0.3 * np.sqrt(area / np.pi)
    shifts = np.zeros((3, 2))
    shifts[1] = factor * limit[1] * np.array([0.6, 0.8])
    shifts[2] = 0.5 * limit[2] * np.array([1.0, 0.0])  # a larger cell, well inside its limit
    t = moved(before, shifts)
    if not trips:
        check_step(t, before, H, area, 0.3, step=7, dt=0.01)
        return
    with pytest.raises(NumericalInstabilityError) as e:
        check_step(t, before, H, area, 0.3, step=7, dt=0.01)
    assert e.value.step == 7 and e.value.cell == int(t.ids[1])
    assert f"{factor * limit[1]:.3g}" in str(e.value)


def test_the_worst_cell_is_named_and_a_wrap_is_not_a_jump():
    before = np.array([[1.0, 0.01], [5.0, 5.0], [9.0, 9.0]])
    after = before.copy()
    after[0, 1] = H - 0.01  # crossed the seam by 0.02 µm
    after[1, 0] += 2.0
    after[2, 0] += 3.0  # the largest ratio
    area = np.full(3, 9.0)
    with pytest.raises(NumericalInstabilityError) as e:
        check_step(tissue_at(after), before, H, area, 0.3, step=1, dt=0.01)
    assert e.value.cell == 2
    check_step(tissue_at(after[:1]), before[:1], H, area[:1], 0.3, step=1, dt=0.01)


@pytest.mark.parametrize("column", ["position", "velocity", "motility"])
def test_a_non_finite_state_names_the_column_and_cell(column):
    before = np.zeros((4, 2)) + 1.0
    t = tissue_at(before.copy())
    t[column][2, 1] = np.nan
    with pytest.raises(NumericalInstabilityError, match=f"{column} became non-finite") as e:
        check_step(t, before, H, None, 0.3, step=3, dt=0.01)
    assert e.value.cell == int(t.ids[2])


def test_a_cell_of_zero_reference_area_may_not_move():
    before = np.array([[1.0, 1.0], [2.0, 2.0]])
    t = tissue_at(before + [[0.0, 0.0], [1e-9, 0.0]])
    with pytest.raises(NumericalInstabilityError):
        check_step(t, before, H, np.array([5.0, 0.0]), 0.3, step=1, dt=0.01)
    check_step(tissue_at(before.copy()), before, H, np.array([5.0, 0.0]), 0.3, step=1, dt=0.01)
