"""Generated worlds keep the pair a passage (``WorldGenConfig.min_passage_m``), or say why not."""

from __future__ import annotations

import numpy as np

from milo.sim.generate import WorldGenConfig, generate_world, narrowest_passage_m, passage_report
from milo.world.model import Obstacle, Path


def test_every_generated_world_keeps_the_passage():
    cfg = WorldGenConfig(obstacle_count_range=(6, 6))  # crowded: many draws must be refused
    for seed in range(40):
        world = generate_world(np.random.default_rng(seed), cfg)
        assert narrowest_passage_m(world.paths, world.obstacles) >= cfg.min_passage_m
        assert passage_report(world, cfg) is None


def test_without_the_check_the_paper_worlds_close_some_passages():
    cfg = WorldGenConfig(obstacle_count_range=(6, 6), min_passage_m=None)
    gaps = [narrowest_passage_m(w.paths, w.obstacles)
            for w in (generate_world(np.random.default_rng(s), cfg) for s in range(40))]
    assert min(gaps) < 0.8


def test_the_check_leaves_the_random_stream_of_unchecked_worlds_alone():
    """With no obstacle refused, a world is drawn exactly as the paper's generator draws it."""
    free = WorldGenConfig(obstacle_count_range=(0, 0))
    a = generate_world(np.random.default_rng(5), free)
    b = generate_world(np.random.default_rng(5), WorldGenConfig(obstacle_count_range=(0, 0), min_passage_m=None))
    assert a.start == b.start
    assert [p.xy.tolist() for p in a.pedestrians] == [p.xy.tolist() for p in b.pedestrians]


def test_a_road_narrower_than_the_pair_is_named():
    cfg = WorldGenConfig(width_range_m=(0.6, 0.7))
    report = passage_report(generate_world(np.random.default_rng(0), cfg), cfg)
    assert report is not None and "narrower than the pair's 0.8 m passage" in report


def test_the_passage_is_the_widest_free_stretch_of_the_narrowest_cross_section():
    road = Path(kind="polyline", points=np.array([[0.0, 0.0], [10.0, 0.0]]), width_m=2.0)
    box = Obstacle(shape="box", center=(5.0, 0.5), size_m=(0.4, 1.0))  # covers y in [0, 1]
    assert abs(narrowest_passage_m((road,), (box,)) - 1.0) <= 0.051
    assert abs(narrowest_passage_m((road,), ()) - 2.0) <= 0.051
