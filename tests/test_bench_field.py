"""The field benchmark's runner (abs_stack.bench.field): grid points that differ only in the
accelerometer's bias share one perfect-knowledge twin, which runs once, and each row's twin is
what that scenario's own twin gives.
"""

from __future__ import annotations

import pytest

from abs_plant.road import perfect_knowledge_twin
from abs_stack.bench.field import field_grid, field_metrics, run_field, twin_parameters
from abs_stack.runs.one_process import run_stack_loop

pytestmark = pytest.mark.slow


def test_the_bias_levels_share_a_twin_equal_to_each_ones_own():
    grid = [s for s in field_grid() if s.name.startswith("dry_kb1_m1_") and "lag10ms" in s.name]
    assert len(grid) == 3                                   # the three accelerometer biases
    rows = run_field(grid, workers=1, progress=False)
    assert [row["name"] for row in rows] == [s.name for s in grid]
    shared = [{k: v for k, v in row["twin"].items() if k != "wall_s"} for row in rows]
    assert shared[0] == shared[1] == shared[2]
    own_twin = perfect_knowledge_twin(grid[2])
    own = field_metrics(run_stack_loop(own_twin, twin_parameters(own_twin)), own_twin)
    assert shared[2] == own
    # The stacks see the bias: their speed estimates differ.
    assert len({row["stack"]["speed_error_max"] for row in rows}) == 3
