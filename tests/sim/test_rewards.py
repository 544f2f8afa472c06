"""Each reward term on hand-built situations: a known collision gives the known penalty."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from milo.geometry import GO2
from milo.sim import COLLISION_TERMS, PAPER_TERMS, SERIOUS_COLLISIONS, TERMS, RewardConfig, make_vec_env
from milo.sim.env import BatchedGuideDogEnv
from milo.world.model import Obstacle, PedestrianTrack

PAPER = {"coll_off": -0.1, "coll_wall": -4.0, "coll_obst": -2.0, "coll_ped": -3.0}


def _env(world, config):
    env = make_vec_env(1, seed=0, scenario=world, config=config)
    env.reset()
    return env


def _flags(env) -> dict[str, bool]:
    collisions, _ = env.reward_features()
    return {name: bool(collisions[0, k]) for k, name in enumerate(COLLISION_TERMS)}


def _handler_body(offset=0.8, elevation=0.5, length=1.0):
    reach = length * math.cos(elevation)
    return np.array([GO2.handle_mount_xy_m[0] - reach * math.cos(offset), -reach * math.sin(offset)])


def test_coefficients_are_the_papers():
    c = RewardConfig().coeffs
    assert set(c) == set(TERMS) and len(PAPER_TERMS) == 14 and (*PAPER_TERMS, "ahead_contact") == TERMS
    for name in COLLISION_TERMS:
        assert c[name] == PAPER[name.rsplit("_", 1)[0]]
    assert (c["vel"], c["lat"], c["yaw"], c["jerk"], c["inner_danger"], c["outer_danger"]) == (
        2.0, -0.1, -0.1, -0.1, -2.0, 1.0)


def test_clear_road_has_no_collision_and_full_outer_reward(exact_config, straight_world):
    env = _env(straight_world(), exact_config)
    assert not any(_flags(env).values())
    _, occ = env.reward_features()
    assert occ[0, 0] == 0.0 and occ[0, 1] == 0.0
    _, reward, _, _, info = env.step(np.zeros((1, 3), np.float32))
    terms = info["reward_terms"]
    assert terms["outer_danger"][0] == pytest.approx(1.0)
    assert terms["vel"][0] == pytest.approx(2.0)  # 0.9 m/s exactly on target
    assert reward[0] == pytest.approx(sum(float(v[0]) for v in terms.values()), abs=1e-5)
    assert reward[0] == pytest.approx(3.0, abs=1e-5)


@pytest.mark.parametrize(("who", "kind"), [("robot", "obst"), ("handler", "obst"), ("robot", "ped"),
                                           ("handler", "ped")])
def test_entity_collisions_give_the_papers_penalty(exact_config, straight_world, who, kind):
    at = np.array([2.0, 0.0]) if who == "robot" else np.array([2.0, 0.0]) + _handler_body()
    if kind == "obst":
        world = straight_world(obstacles=(Obstacle(shape="cylinder", center=tuple(at), radius_m=0.15),))
    else:
        ped = PedestrianTrack(times_s=np.array([0.0, 60.0]), xy=np.array([at, at]), radius_m=0.2)
        world = straight_world(pedestrians=(ped,))
    # the paper's rigid handler: one that follows would not stand in the obstacle put at its place
    env = _env(world, dataclasses.replace(exact_config, handler_model="rigid"))
    flags = _flags(env)
    assert flags[f"coll_{kind}_{who}"]
    other = "handler" if who == "robot" else "robot"
    assert not flags[f"coll_{kind}_{other}"]
    env.set_speed(1e-6)  # stay in place for the step
    _, _, _, _, info = env.step(np.zeros((1, 3), np.float32))
    assert info["reward_terms"][f"coll_{kind}_{who}"][0] == pytest.approx(PAPER[f"coll_{kind}"])
    assert info["collisions"][0, COLLISION_TERMS.index(f"coll_{kind}_{who}")]


def test_handler_against_wall_and_off_road(exact_config, straight_world):
    # a 1.2 m path with a wall on the right: the paper's rigid handler (0.63 m right of the robot) hits it
    rigid = dataclasses.replace(exact_config, handler_model="rigid")
    env = _env(straight_world(width_m=1.2, walls="right"), rigid)
    flags = _flags(env)
    assert flags["coll_wall_handler"] and not flags["coll_wall_robot"]
    # no wall: the handler's circle now leaves the path
    flags = _flags(_env(straight_world(width_m=1.2), rigid))
    assert flags["coll_off_handler"] and not flags["coll_off_robot"] and not flags["coll_wall_handler"]


def test_robot_off_road_and_wall(exact_config, straight_world):
    flags = _flags(_env(straight_world(width_m=1.0, start=(2.0, 0.5, 0.0), handler_side="left"), exact_config))
    assert flags["coll_off_robot"]
    flags = _flags(_env(straight_world(width_m=1.0, walls="left", start=(2.0, 0.47, 0.0)), exact_config))
    assert flags["coll_wall_robot"]


def test_gaps_do_not_count_as_off_road(straight_world):
    from milo.sim import SimConfig

    world = straight_world(width_m=3.0)
    env = make_vec_env(8, seed=4, scenario=world, config=SimConfig(gap_prob=1.0))
    env.reset()
    assert (env.grids == 7).any()  # gaps are baked in
    collisions, _ = env.reward_features()
    assert not collisions[:, 0].any()


def test_danger_zone_occupancy_is_the_area_fraction(exact_config, straight_world):
    mid = np.array([2.0, 0.0]) + 0.5 * _handler_body()
    world = straight_world(obstacles=(Obstacle(shape="cylinder", center=tuple(mid), radius_m=0.1),))
    env = _env(world, exact_config)
    flags = _flags(env)
    assert not flags["coll_obst_robot"] and not flags["coll_obst_handler"]
    _, occ = env.reward_features()
    assert occ[0, 0] == pytest.approx((0.1 / 0.6) ** 2, rel=0.25)
    assert occ[0, 1] == pytest.approx((0.1 / 1.2) ** 2, rel=0.25)
    env.set_speed(1e-6)
    _, _, _, _, info = env.step(np.zeros((1, 3), np.float32))
    assert info["reward_terms"]["inner_danger"][0] == pytest.approx(-2.0 * occ[0, 0], rel=1e-3)
    assert info["reward_terms"]["outer_danger"][0] == pytest.approx(1.0 - occ[0, 1], rel=1e-3)


def test_velocity_lateral_yaw_and_jerk_terms(exact_config, straight_world):
    env = _env(straight_world(), exact_config)
    a0 = np.array([[1.0, 0.5, -0.4]], np.float32)
    _, _, _, _, info = env.step(a0)
    t = info["reward_terms"]
    assert info["twist"][0, 0] == pytest.approx(1.4)  # 0.9 m/s default + 0.5 m/s per unit action
    assert t["vel"][0] == pytest.approx(2.0 * math.exp(-(0.5**2) / 0.3**2), rel=1e-5)
    assert t["lat"][0] == pytest.approx(-0.1 * 0.25)
    assert t["yaw"][0] == pytest.approx(-0.1 * 0.16)
    assert t["jerk"][0] == 0.0  # first step: no previous action
    a1 = np.array([[0.0, -0.5, -0.4]], np.float32)
    _, _, _, _, info = env.step(a1)
    assert info["reward_terms"]["jerk"][0] == pytest.approx(-0.1 * (1.0 + 1.0))


def _ahead_env(coeff: float, seed: int = 3) -> BatchedGuideDogEnv:
    coeffs = {**RewardConfig().coeffs, "ahead_contact": coeff}
    # blind pedestrians walk their routes and the rigid handler stays at its offset, so the look-ahead
    # knows where everyone will be (a following handler is foretold where it would settle)
    env = make_vec_env(16, seed=seed, obs_size_px=40, pedestrian_avoidance=None, autoreset=False,
                       rewards=RewardConfig(coeffs=coeffs), handler_model="rigid")
    env.reset()
    return env


def test_ahead_contact_is_off_by_default_so_the_papers_reward_is_unchanged() -> None:
    assert RewardConfig().coeffs["ahead_contact"] == 0.0
    env = _ahead_env(0.0)
    for _ in range(10):
        _, reward, _, _, info = env.step(np.zeros((16, 3), np.float32))
        assert not info["reward_raw"]["ahead_contact"].any()
        np.testing.assert_allclose(reward, sum(info["reward_terms"][n] for n in PAPER_TERMS), rtol=1e-5)


def test_ahead_contact_foretells_the_contacts_of_walking_straight_on() -> None:
    # walking straight at the default speed, the look-ahead at 0.5 / 1.0 / 1.5 s (2 / 4 / 6 steps)
    # must equal the share of those later steps at which a serious contact really happens
    env = _ahead_env(-3.0)
    dt = env.cfg.dt_s
    lags = [round(h / dt) for h in env.cfg.rewards.ahead_horizons_s]
    ahead, contact = [], []
    for _ in range(60):
        info = env.step(np.zeros((16, 3), np.float32))[4]
        ahead.append(info["reward_raw"]["ahead_contact"])
        contact.append(info["collisions"][:, list(SERIOUS_COLLISIONS)].any(axis=1))
        np.testing.assert_allclose(info["reward_terms"]["ahead_contact"], -3.0 * ahead[-1], rtol=1e-6)
    ahead_a, contact_a = np.array(ahead), np.array(contact, dtype=float)
    t = np.arange(len(ahead) - max(lags))
    foretold = np.mean([contact_a[t + lag] for lag in lags], axis=0)
    assert (foretold > 0).sum() >= 10  # the straight walks do run into things
    assert np.mean(np.isclose(ahead_a[t], foretold)) >= 0.99


def test_ahead_horizons_must_be_positive() -> None:
    with pytest.raises(ValueError, match="ahead_horizons_s"):
        RewardConfig(ahead_horizons_s=(0.5, 0.0))
