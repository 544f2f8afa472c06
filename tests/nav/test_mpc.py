"""BEV model-predictive control: choices on hand-painted BEVs, the handler's part, a real simulator run."""

from __future__ import annotations

import numpy as np
import pytest

from milo.geometry import LIMITS, action_to_twist, distance_to_occupied_px
from milo.learn.evaluate import ZeroPolicy, evaluate
from milo.nav.mpc import BevMPC, BevMPCConfig, SimBevMPC, candidate_poses
from milo.sim.env import make_vec_env
from milo.spec import FRAME_STACK, PALETTE, Label, pixel_to_body

SIZE = 40
HANDLER_BEHIND = np.array([[-1.0, 0.0]])


def bev(fn) -> np.ndarray:
    """(1, 9, SIZE, SIZE) uint8 stack, every frame the labels ``fn(x, y)`` gives body-frame points."""
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    x, y = pixel_to_body(rows, cols, 4.0, SIZE)
    rgb = np.moveaxis(PALETTE[fn(x, y)], -1, 0)
    return np.tile(rgb, (FRAME_STACK, 1, 1))[None].astype(np.uint8)


def road(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.full(x.shape, int(Label.WALKABLE))


def act(obs: np.ndarray, handler: np.ndarray = HANDLER_BEHIND, config: BevMPCConfig | None = None) -> np.ndarray:
    return BevMPC(config).act(obs, np.array([LIMITS.target_forward_mps]), handler, np.zeros((1, 3)))[0]


def test_open_ground_walks_straight_on_at_about_the_default_speed() -> None:
    a = act(bev(road))
    assert abs(a[1]) < 1e-6 and abs(a[2]) < 1e-6  # a symmetric scene gives a symmetric average
    assert -0.3 < a[0] <= 0.0
    np.testing.assert_array_equal(act(bev(road), config=BevMPCConfig(temperature=0.0)), [0.0, 0.0, 0.0])


def test_obstacle_ahead_left_is_passed_on_the_right() -> None:
    def scene(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        box = (np.abs(x - 1.3) < 0.2) & (np.abs(y - 0.3) < 0.35)
        return np.where(box, int(Label.OBJECT), int(Label.WALKABLE))

    planner = BevMPC()
    obs = bev(scene)
    costs = planner.costs(obs, np.array([0.9]), HANDLER_BEHIND, np.zeros((1, 3)))[0]
    straight = np.flatnonzero((planner.candidates == 0).all(axis=1))[0]
    assert costs[straight] > planner.cfg.contact_cost  # walking on would touch the box
    assert planner.candidates[costs.argmin(), 1] < 0  # the best single command steps right, past the box's short side
    assert planner.choose(costs[None])[0, 1] < -0.1


def test_regret_marks_a_command_that_runs_into_what_the_planner_avoids() -> None:
    def scene(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        box = (np.abs(x - 1.3) < 0.2) & (np.abs(y - 0.3) < 0.35)
        return np.where(box, int(Label.OBJECT), int(Label.WALKABLE))

    planner = BevMPC()
    obs = np.repeat(bev(scene), 3, axis=0)
    args = (np.full(3, 0.9), np.repeat(HANDLER_BEHIND, 3, axis=0), np.zeros((3, 3)))
    costs = planner.costs(obs, *args)
    best = planner.candidates[costs[0].argmin()]
    others = np.array([[0.0, 0.0, 0.0], best, [0.0, 0.5, 0.0]], dtype=np.float32)  # on, the best, left into it
    actions, regret = planner.act_with_regret(obs, *args, others)
    np.testing.assert_array_equal(actions, planner.act(obs, *args))
    assert regret[0] > planner.cfg.contact_cost and regret[1] == pytest.approx(0.0, abs=1e-4)
    assert regret[2] > regret[1] and (regret >= 0).all()
    with pytest.raises(ValueError, match=r"extra_actions must be \(N=3, K, 3\)"):
        planner.costs(obs, *args, others)


def test_wall_across_the_way_slows_the_pair_down() -> None:
    wall = bev(lambda x, y: np.where(np.abs(x - 1.2) < 0.1, int(Label.WALL), int(Label.WALKABLE)))
    assert act(wall)[0] < -0.4
    assert act(bev(road))[0] > -0.3


def test_the_handler_is_checked_where_the_handle_puts_them() -> None:
    # a post 0.5 m to the left ahead: clear of the robot, in the way of a handler walking 0.5 m to its left
    post = bev(lambda x, y: np.where(np.hypot(x - 0.3, y - 0.5) < 0.12, int(Label.OBJECT), int(Label.WALKABLE)))
    planner = BevMPC(BevMPCConfig(clearance_cost=0.0))
    straight = np.flatnonzero((planner.candidates == 0).all(axis=1))[0]

    def cost(handler: list[float]) -> float:
        return float(planner.costs(post, np.array([0.9]), np.array([handler]), np.zeros((1, 3)))[0, straight])

    assert cost([-1.0, 0.5]) > planner.cfg.contact_cost
    assert cost([-1.0, -0.5]) < 1.0


def test_candidate_poses_hold_then_go_straight() -> None:
    cfg = BevMPCConfig(horizon_steps=3, hold_steps=1)
    twist = np.array([[[1.0, 0.0, 2.0]]])
    poses = candidate_poses(np.zeros((1, 3)), twist, cfg, dt_s=0.5)
    assert poses.shape == (1, 3, 1, 3)
    np.testing.assert_allclose(poses[0, :, 0, 2], [1.0, 1.0, 1.0])  # yaw only while held
    step = poses[0, 2, 0, :2] - poses[0, 1, 0, :2]
    np.testing.assert_allclose(step, 0.5 * np.array([np.cos(1.0), np.sin(1.0)]))


def test_action_scaling_follows_the_speed_request() -> None:
    a = np.array([[0.0, 1.0, -1.0]])
    full = [[0.9, LIMITS.max_lateral_mps, -LIMITS.max_yaw_radps]]
    np.testing.assert_allclose(action_to_twist(a, np.array([0.9])), full)
    np.testing.assert_allclose(action_to_twist(a, np.array([0.45])), 0.5 * action_to_twist(a, np.array([0.9])))
    env = make_vec_env(2, seed=0, obs_size_px=40)
    env.reset()
    two = np.tile(a, (2, 1))
    np.testing.assert_allclose(env.action_to_twist(two), action_to_twist(two, env.speed_mps))


def test_bad_input_is_refused_with_what_was_wrong() -> None:
    planner = BevMPC()
    args = (np.array([0.9]), HANDLER_BEHIND, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="uint8 BEV stacks"):
        planner.costs(bev(road).astype(np.float32), *args)
    with pytest.raises(ValueError, match="uint8 BEV stacks"):
        planner.costs(bev(road)[:, :3], *args)
    odd = bev(road)
    odd[0, 6:9, 5, 7] = (1, 2, 3)
    with pytest.raises(ValueError, match=r"pixel \(0, 5, 7\) has colour \(1, 2, 3\)"):
        planner.costs(odd, *args)
    with pytest.raises(ValueError, match="temperature"):
        BevMPCConfig(temperature=-1.0)
    with pytest.raises(ValueError, match="hold_steps"):
        BevMPCConfig(horizon_steps=3, hold_steps=4)
    with pytest.raises(ValueError, match="unknown viewport"):
        BevMPCConfig(viewport_m=5.0)
    with pytest.raises(RuntimeError, match="no env"):
        SimBevMPC().act(bev(road))


def test_in_the_simulator_it_keeps_far_more_episodes_free_of_contacts_than_walking_straight() -> None:
    kw = {"num_episodes": 30, "seed": 7, "num_envs": 30, "obs_size_px": 40}
    mpc, straight = evaluate(SimBevMPC(), **kw), evaluate(ZeroPolicy(), **kw)
    assert mpc.success_rate >= straight.success_rate + 0.3
    assert mpc.mean_forward_mps > 0.6


def test_distance_to_occupied_is_the_exact_euclidean_distance() -> None:
    rng = np.random.default_rng(5)
    occupied = rng.random((23, 31)) < 0.03
    rows, cols = np.mgrid[0:23, 0:31]
    hits = np.argwhere(occupied)
    brute = np.sqrt(((rows[..., None] - hits[:, 0]) ** 2 + (cols[..., None] - hits[:, 1]) ** 2).min(axis=-1))
    assert np.array_equal(distance_to_occupied_px(occupied), brute.astype(np.float32))
    assert np.isinf(distance_to_occupied_px(np.zeros((4, 4), bool))).all()
    with pytest.raises(ValueError, match="mask"):
        distance_to_occupied_px(np.zeros((2, 4, 4), bool))


def test_the_same_bevs_give_bit_identical_costs_on_every_call() -> None:
    # a seeded evaluation of the planner (and the imitation labels it gives) must repeat exactly;
    # OpenCV's exact distance transform alone varied in its last bits from call to call
    env = make_vec_env(50, seed=4_000_003, obs_size_px=SIZE)
    obs, _ = env.reset()
    planner = BevMPC(BevMPCConfig(clearance_m=0.4, clearance_cost=4.0))  # the imitation teacher
    costs = [planner.costs(obs, env.speed_mps, env.handler_body, env.prev_actions) for _ in range(5)]
    for c in costs[1:]:
        assert np.array_equal(c, costs[0])
