"""``milo perceive``'s stage pictures say what they show."""

from __future__ import annotations

import numpy as np

from milo.perception.pictures import bev_pair, titled
from milo.perception.pipeline import FusedBev
from milo.spec import Label, colorize


def test_a_title_strip_sits_above_the_picture_and_carries_text() -> None:
    rgb = np.zeros((50, 300, 3), np.uint8)
    out = titled(rgb, "walkable mask (green)")
    assert out.shape == (72, 300, 3) and (out[22:] == rgb).all()
    assert (out[:22] < 128).any() and (out[:22] == 255).mean() > 0.8


def test_the_bev_pair_names_its_halves() -> None:
    fused = np.full((200, 200), int(Label.WALKABLE), np.uint8)
    truth = np.full((200, 200), int(Label.WALL), np.uint8)
    pair = bev_pair(FusedBev(labels=fused, degraded=(), pedestrians=(), handler=None), truth)
    assert pair.shape == (22 + 400, 400 + 6 + 400, 3)
    assert (pair[22:, :400] == colorize(fused)[0, 0]).all() and (pair[22:, 406:] == colorize(truth)[0, 0]).all()
    assert (pair[:22, :400] < 128).any() and (pair[:22, 406:] < 128).any()
