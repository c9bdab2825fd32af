"""Shared test helpers."""

from __future__ import annotations

import numpy as np
import pytest


def count_rows(sim):
    """Wrap ``sim.step_state`` (the raw simulator's own, as an instance attribute) so that
    every row it evaluates is counted in ``sim.rows_evaluated`` (resettable): an independent
    count to check the library's transition accounting against. Returns ``sim``."""
    raw = sim.step_state
    sim.rows_evaluated = 0

    def step_state(x, u):
        sim.rows_evaluated += np.atleast_2d(x).shape[0]
        return raw(x, u)

    sim.step_state = step_state
    return sim


@pytest.fixture
def step_state_counter():
    """:func:`count_rows`, as a fixture."""
    return count_rows


def edit_header(src, dst, key, **changes):
    """Copy a safetensors file, changing one tensor's header entry (dtype or shape) in place:
    the bytes stay, only what they are said to be changes."""
    import json
    import struct

    raw = src.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    header[key].update(changes)
    blob = json.dumps(header).encode()
    dst.write_bytes(struct.pack("<Q", len(blob)) + blob + raw[8 + n:])
