"""View-sequence navigation (Ch. 6): records, the noise-level radius, and a taught route
followed from the memory alone."""

from __future__ import annotations

import numpy as np
import pytest

from telesdm.mobile.arena import Arena, equalise
from telesdm.mobile.navigation import follow, horizontal_shift, path_deviation, teach
from telesdm.mobile.view_memory import ViewSequenceMemory
from telesdm.mobile.world import Pose

SHORT = "F" * 6 + "LL" + "F" * 5 + "S"


@pytest.mark.parametrize(
    ("mode", "bits"), [("arithmetic", 41064), ("bitwise", 41064), ("sum", 82024)]
)
def test_records_have_the_thesis_vector_bits(mode: str, bits: int) -> None:
    """Table 6.1's 'vector bits': 5120 pixels of 8 (16 in sum code) bits plus 13 bytes."""
    mem = ViewSequenceMemory((64, 80), mode=mode)
    assert mem.n_bits == bits
    x = mem.vector(np.full((64, 80), 200, np.uint8), seq_id=3, i=7, timestamp=99, motion="L")
    assert x.shape == (mem.width,)
    assert mem._decode(x)[:2] == (7, "L")


def test_equalise_spreads_the_grey_levels() -> None:
    grey = np.linspace(100, 120, 64 * 80).reshape(64, 80)
    out = equalise(grey)
    assert out.min() == 0 and out.max() == 255


def test_horizontal_shift_measures_a_turn(arena: Arena) -> None:
    a = arena.grab(Pose(0.0, 0.0, 30.0))
    b = arena.grab(Pose(0.0, 0.0, 36.0))  # 6 deg to the left: 8 px at 0.75 deg per px
    assert horizontal_shift(b, a) == 8
    assert horizontal_shift(a, b) == -8


def test_the_radius_is_twenty_percent_above_the_noise_of_three_images(arena: Arena) -> None:
    route = teach(arena, SHORT)
    mem = ViewSequenceMemory((64, 80)).fit(route.records, route.noise_images)
    assert mem.noise_level_ > 0
    assert mem.radius_ == pytest.approx(1.2 * mem.noise_level_)
    assert mem.sdm is not None and mem.sdm.n_locations == len(SHORT)


@pytest.mark.parametrize("mode", ["arithmetic", "bitwise", "sum"])
def test_an_autonomous_run_follows_a_short_taught_route(arena: Arena, mode: str) -> None:
    route = teach(arena, SHORT)
    mem = ViewSequenceMemory((64, 80), mode=mode).fit(route.records, route.noise_images)
    rng = np.random.default_rng(4)
    start = Pose(route.poses[0].x_m + 0.02, route.poses[0].y_m - 0.02, 4.0)
    run = follow(arena, mem, start, rng=rng)
    assert run.stopped and not run.left_arena
    assert np.hypot(*(run.path[-1] - route.path[-1])) < 0.1
    assert path_deviation(run.path, route.path).mean() < 0.05
    assert run.indices[-1] == len(SHORT) - 1


def test_a_memory_of_another_route_does_not_lead_there(arena: Arena) -> None:
    """The route is in the memory, not in the robot: taught 'turn right', it turns right."""
    right = teach(arena, "F" * 6 + "RR" + "F" * 5 + "S")
    mem = ViewSequenceMemory((64, 80)).fit(right.records, right.noise_images)
    run = follow(arena, mem, right.poses[0], rng=np.random.default_rng(5))
    assert run.stopped
    assert run.path[-1][1] < right.path[0][1] - 0.05  # it ended south of the start
