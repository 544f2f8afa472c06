"""The walkable layer's shape: straight on, junctions, bends, dead ends and narrowing on painted BEVs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from milo.speech.layout import LayoutReader, corridor_heading

from .conftest import corridor, paint, right_branch


@pytest.fixture(scope="module")
def reader():
    return LayoutReader()


def test_a_straight_corridor_simply_goes_on(reader):
    layout = reader.read(corridor(2.0), 0.0, 0.0)
    assert layout.kind is None and layout.width_here_m == pytest.approx(2.0, abs=0.1)


def test_a_branch_to_the_right_is_a_junction_with_straight_on(reader):
    layout = reader.read(right_branch(at_m=1.3), 0.0, 0.0)
    assert layout.kind == "junction" and layout.options == ("straight", "right")
    assert layout.distance_m == pytest.approx(1.3, abs=0.35)


def test_a_turned_body_reads_the_corridor_along_the_direction_of_travel(reader):
    yaw = math.radians(25)
    c, s = math.cos(yaw), math.sin(yaw)
    turned = paint(lambda x, y: np.abs(s * x + c * y) <= 1.0)  # the corridor along world x, body turned 25 deg left
    assert reader.read(turned, yaw, 0.0).kind is None
    assert reader.read(turned, yaw, yaw).kind == "junction", "read along the body, its edges look like branches"


def test_a_tee_with_a_wall_across_is_left_and_right(reader):
    bev = paint(lambda x, y: (np.abs(y) <= 0.9) | ((x >= 0.6) & (x <= 1.8)), wall=lambda x, y: (x > 1.8) & (x < 1.9))
    walls = np.column_stack([np.full(20, 1.85), np.linspace(-1.5, 1.5, 20)])
    layout = reader.read(bev, 0.0, 0.0, walls)
    assert layout.kind == "junction" and layout.options == ("left", "right")


def test_a_walled_corner_is_a_bend_and_an_unseen_side_no_claim(reader):
    bend = paint(lambda x, y: ((np.abs(y) <= 0.8) & (x <= 1.9)) | ((x >= 0.6) & (x <= 1.9) & (y > 0)),
                 wall=lambda x, y: ((y < -0.8) & (y > -0.9)) | ((x > 1.9) & (x < 1.96)))
    walls = np.column_stack([np.full(20, 1.93), np.linspace(-1.5, 1.5, 20)])
    assert reader.read(bend, 0.0, 0.0, walls).options == ("left",)
    assert reader.read(bend, 0.0, 0.0, walls).kind == "bend"
    unwalled = paint(lambda x, y: ((np.abs(y) <= 0.8) & (x <= 1.9)) | ((x >= 0.6) & (x <= 1.9) & (y > 0)))
    assert reader.read(unwalled, 0.0, 0.0, walls).kind is None, "the right side may be a branch not yet seen"


def test_a_doorway_ahead_is_the_path_narrowing(reader):
    door = paint(lambda x, y: (np.abs(y) <= 1.2) & ~((np.abs(x - 1.2) <= 0.15) & (np.abs(y) > 0.5)))
    layout = reader.read(door, 0.0, 0.0)
    assert layout.kind == "narrowing" and layout.width_ahead_m == pytest.approx(1.0, abs=0.1)


def test_unseen_floor_at_start_up_gives_no_layout(reader):
    assert reader.read(paint(lambda x, y: (np.abs(y) <= 0.2) | (x > 1.0)), 0.0, 0.0).kind is None
    with pytest.raises(ValueError, match="BEV labels"):
        reader.read(np.zeros((10, 10), dtype=np.uint8), 0.0, 0.0)


def test_corridor_heading_snaps_a_swerve_to_the_walls():
    xs = np.linspace(-3, 3, 30)
    walls = np.concatenate([np.column_stack([xs, np.full(30, y), np.zeros(30), np.full(30, 0.05), np.full(30, 0.05)])
                            for y in (-1.2, 1.2)])
    assert corridor_heading(math.radians(20), walls, np.zeros(2)) == pytest.approx(0.0, abs=1e-6)
    assert corridor_heading(math.radians(80), walls, np.zeros(2)) == pytest.approx(math.pi / 2, abs=1e-6)
    assert corridor_heading(0.3, None, np.zeros(2)) == 0.3
