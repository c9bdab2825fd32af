"""Shared test helpers."""

from __future__ import annotations

import numpy as np


def count_step_state_rows(sim) -> dict:
    """Wrap ``sim.step_state`` (the raw simulator's own) so that every row it evaluates is
    counted in the returned dict's ``"rows"``: an independent count to check the library's
    transition accounting against."""
    seen = {"rows": 0}
    raw = sim.step_state

    def step_state(x, u):
        seen["rows"] += np.atleast_2d(x).shape[0]
        return raw(x, u)

    sim.step_state = step_state
    return seen


import pytest  # noqa: E402


@pytest.fixture
def step_state_counter():
    """:func:`count_step_state_rows`, as a fixture."""
    return count_step_state_rows
