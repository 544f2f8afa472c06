"""The copied real frames and the synthetic stand-ins made from them."""

from __future__ import annotations

import numpy as np
import pytest

from milo.perception.real_frames import FRAMES_DIR, REAL_FRAMES, STAND_INS, all_conditions, real_frame


def test_the_real_frames_ship_with_their_masks_and_readme():
    assert (FRAMES_DIR / "README.md").is_file()
    for name in REAL_FRAMES:
        f = real_frame(name)
        assert f.real and f.image.shape == (152, 362, 3) and f.image.dtype == np.uint8
        assert f.walkable.dtype == bool and 0.1 < f.walkable.mean() < 0.4
    with pytest.raises(ValueError, match="outdoor"):
        real_frame("glass_corridor")


def test_stand_ins_are_marked_synthetic_and_deterministic():
    frames = all_conditions()
    assert [f.name for f in frames] == [*REAL_FRAMES, *STAND_INS]
    for f in frames[len(REAL_FRAMES):]:
        assert not f.real and "stand-in" in f.source
        np.testing.assert_array_equal(f.image, STAND_INS[f.name]().image)


def test_stand_in_masks_follow_from_the_real_ones():
    outdoor, snow = real_frame("outdoor"), real_frame("snow")
    glass = STAND_INS["glass_corridor"]()
    assert not (glass.walkable & ~outdoor.walkable).any() and glass.walkable.sum() > 0.95 * outdoor.walkable.sum()
    for name, base in (("tiled_plaza", outdoor), ("gravel_path", snow)):
        f = STAND_INS[name]()
        np.testing.assert_array_equal(f.walkable, base.walkable)
        assert (f.image[f.walkable] != base.image[f.walkable]).any(axis=1).mean() > 0.8
    tiles = STAND_INS["tiled_plaza"]()
    np.testing.assert_array_equal(tiles.image[~tiles.walkable], outdoor.image[~outdoor.walkable])
    assert not STAND_INS["facing_wall"]().walkable.any()
