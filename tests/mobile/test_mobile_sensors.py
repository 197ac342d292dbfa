"""The laser and the omni camera measure the geometry they are put in, in the robot's frame,
and the heading alignment of Sect. 8.2.1/8.2.2 undoes a turn on the spot."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from telesdm.mobile.furniture import Part, make_body
from telesdm.mobile.layout import ROOMS
from telesdm.mobile.sensors import Laser360, OmniCamera, align_scan, edge_slices
from telesdm.mobile.world import Lighting, OfficeWorld, Pose, direct_client

BOX = (-2.0, 3.0, -1.0, 1.5)  # x0, x1, y0, y1 of the inner faces, metres


@pytest.fixture(scope="module")
def box_room() -> Iterator[object]:
    """A 5 m x 2.5 m room of four walls (and two coloured panels for the camera)."""
    c = direct_client()
    x0, x1, y0, y1 = BOX
    t = 0.05
    for centre, half in (
        (((x0 + x1) / 2, y0 - t, 1.0), ((x1 - x0) / 2 + 2 * t, t, 1.0)),
        (((x0 + x1) / 2, y1 + t, 1.0), ((x1 - x0) / 2 + 2 * t, t, 1.0)),
        ((x0 - t, (y0 + y1) / 2, 1.0), (t, (y1 - y0) / 2 + 2 * t, 1.0)),
        ((x1 + t, (y0 + y1) / 2, 1.0), (t, (y1 - y0) / 2 + 2 * t, 1.0)),
    ):
        make_body(c, [Part(centre, half, (0.8, 0.8, 0.8))])
    make_body(c, [Part((x1 - 0.01, 0.5, 1.4), (0.01, 0.4, 0.3), (0.1, 0.1, 0.6))])
    make_body(c, [Part((-0.5, y1 - 0.01, 1.3), (0.6, 0.01, 0.4), (0.7, 0.1, 0.1))])
    yield c
    c.disconnect()


def _expected_ranges(laser: Laser360, pose: Pose) -> np.ndarray:
    """Distance from each scanner to the box's walls along each beam, analytically."""
    start, end = laser.rays(pose)
    d = (end - start)[:, :2] / laser.max_range_m
    x0, x1, y0, y1 = BOX
    with np.errstate(divide="ignore"):
        tx = np.where(d[:, 0] > 0, (x1 - start[:, 0]) / d[:, 0], (x0 - start[:, 0]) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (y1 - start[:, 1]) / d[:, 1], (y0 - start[:, 1]) / d[:, 1])
    return np.minimum(np.abs(tx), np.abs(ty))


@pytest.mark.parametrize("heading", [0.0, 33.0, 217.5])
def test_laser_in_a_box_room_returns_the_distances_to_its_walls(box_room, heading: float) -> None:
    laser = Laser360(noise_m=0.0)
    pose = Pose(0.4, 0.2, heading)
    ranges, ids = laser.scan(box_room, pose)
    assert ranges.shape == (722,) and laser.n_beams == 722  # two scanners x 361 beams
    assert np.all(ids >= 0)
    np.testing.assert_allclose(ranges, _expected_ranges(laser, pose), atol=0.005)


def test_laser_rays_start_outside_the_robot_and_never_hit_it(office: OfficeWorld) -> None:
    office.set_day(0)
    laser = Laser360(noise_m=0.0)
    for name in ("Office 1", "Hallway 3", "Workshop"):
        pose = office.visit(name, people=False)
        _, ids = laser.scan(office.client, pose)
        assert office.robot not in set(ids.tolist())


def test_aligned_scan_does_not_change_when_the_robot_turns_on_the_spot(box_room) -> None:
    laser = Laser360(noise_m=0.0, mount_m=0.0)  # both scanners at the centre: a pure turn
    raw_a, _ = laser.scan(box_room, Pose(0.4, 0.2, 20.0))
    raw_b, _ = laser.scan(box_room, Pose(0.4, 0.2, 20.0 + 90.0))
    a = align_scan(raw_a, laser.angles_deg, 20.0)
    b = align_scan(raw_b, laser.angles_deg, 110.0)
    assert np.median(np.abs(raw_a - raw_b)) > 0.2  # the raw readings did move
    assert np.median(np.abs(a - b)) < 0.01  # the compass-aligned vector did not


def test_edge_slices_turn_with_the_heading_and_the_aligned_ones_stay(box_room) -> None:
    cam = OmniCamera(noise_gray=0.0)
    light = Lighting()
    pano_a = cam.panorama(box_room, Pose(0.3, 0.1, 0.0), light)
    pano_b = cam.panorama(box_room, Pose(0.3, 0.1, 120.0), light)
    raw_a, raw_b = edge_slices(pano_a, None), edge_slices(pano_b, None)
    assert raw_a.shape == (36,) and raw_a.sum() > 100
    # a turn of +120 deg moves what was in slice k + 12 into slice k
    assert np.abs(raw_b - np.roll(raw_a, -12)).sum() < 0.2 * np.abs(raw_b - raw_a).sum()
    aligned_a, aligned_b = edge_slices(pano_a, 0.0), edge_slices(pano_b, 120.0)
    assert np.abs(aligned_a - aligned_b).sum() < 0.1 * aligned_a.sum()


def test_panorama_columns_look_counter_clockwise_from_the_heading(box_room) -> None:
    """The blue panel on the east wall is ahead at heading 0 and at the left at heading -90."""
    cam = OmniCamera(noise_gray=0.0)

    def blue_column(heading: float) -> float:
        v, r, c = cam._map()
        views = cam.views(box_room, Pose(0.3, 0.1, heading), Lighting()).astype(float)
        blue = (views[..., 2] - views[..., 0])[v, r, c]  # (rows, 360)
        return float(np.argmax(blue.sum(axis=0)))

    assert min(blue_column(0.0), 360 - blue_column(0.0)) < 15
    assert abs(blue_column(-90.0) - 90) < 15


def test_office_days_are_deterministic_and_differ(office: OfficeWorld) -> None:
    office.set_day(3)
    first = office.visit("Lab 1"), office.door_open("Lab 1"), office.lighting
    office.set_day(4)
    office.visit("Lab 1")
    office.set_day(3)
    again = office.visit("Lab 1"), office.door_open("Lab 1"), office.lighting
    assert first == again
    assert len(ROOMS) == 18 and len({r.kind for r in ROOMS}) == 7
