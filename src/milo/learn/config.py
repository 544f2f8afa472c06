"""Training configuration: one keyword-only dataclass, converted to rsl-rl's dict at the boundary
(``TrainConfig``), and beside it the privileged expert's and the imitation's (``ExpertConfig``,
``ImitationConfig``; ``milo.learn.expert``, ``milo.learn.imitate``), kept here so that the CLI's
flags are built without importing torch or the simulator.

Defaults are the paper's PPO table (appendix "Reinforcement Learning"), except where training
on two CPU cores needs otherwise; each such choice is stated on its field. Where rsl-rl 6.1's
own defaults differ from the paper:

- learning rate: rsl-rl's ``PPO`` defaults to 1e-3, the paper uses 3e-4. We start at 3e-4.
- schedule: rsl-rl defaults to ``"adaptive"``, which rescales the learning rate after every
  mini-batch to keep the policy's KL change near ``desired_kl`` (the paper's 0.01 only means
  something under it), so 3e-4 would only be the starting value. With our 256-sample
  mini-batches it held the rate at a median 5e-5 (10th percentile: its 1e-5 floor; 90th:
  1.1e-4) over 176 iterations, 6x below the paper's stated 3e-4, so we train ``"fixed"`` at
  3e-4 (held-out quality at 150 iterations was the same within noise: 15 % vs 10 % of 100
  episodes collision-free). ``desired_kl`` is kept for ``--schedule adaptive``.
- observation normalisation: the paper's table says "True", but rsl-rl's ``CNNModel``
  normalises only 1-D groups and never image groups, and our only group is the BEV image. The
  adapter scales it to [0, 1] instead (``milo.learn.rsl_env``), so the flag is left off.
- off-road penalty (training only; the simulator keeps the paper's coefficients): with the
  paper's -0.1 the empty off-road area is the best place to walk, because nothing can be hit
  there and the outer safety zone is always clear (+1 per step, more than on any walled path),
  so leaving the path costs 0.2 per step and wins. A first run showed it: the robot's off-road
  step share rose from 0.70 to 0.81 in 20 iterations (walking straight: 0.60). Ending episodes
  at contacts (``terminate_on_collision``) makes the empty ground more attractive still: with
  -1.0 / -0.5 a 15-minute run's robot was off-road in 31 % of held-out steps (7.9 % without
  termination), so we train with -2.0 (robot) and -1.0 (handler, who cannot always fit on a
  1.1 m path), see ``reward_coeffs``. A step off-road then still pays about 0 instead of the
  about +3 on the path, so ending the episode on purpose never pays.
- value clipping: rsl-rl clips value updates to +-0.2 per iteration, sized for rewards scaled
  by the sim's dt; the paper's rewards are per step, so we train without it
  (``use_clipped_value_loss``).
- policy noise: rsl-rl's Gaussian starts at std 1.0; actions are clipped to [-1, 1], where a
  std of 1.0 puts a third of the samples on the clip and makes the jerk term dominate, so we
  start at 0.5 (``init_noise_std``).
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

from milo.nav.mpc import BevMPCConfig, RolloutConfig
from milo.spec import BEV_SIZE_PX

CNN_TABLE: dict[str, Any] = {
    "output_channels": [32, 64, 64],
    "kernel_size": [8, 4, 3],
    "stride": [4, 2, 1],
    "activation": "elu",
}
"""The paper's CNN (channels 32/64/64, kernels 8/4/3, strides 4/2/1, ELU), rsl-rl ``CNN`` keywords."""

MIN_OBS_SIZE_PX = 36
"""Smallest input the paper's CNN accepts unpadded (8 + 4 * (4 + 2 * (3 - 1) - 1) px); 40 is the
smallest divisor of 200 above it."""

CNN_PADDINGS: tuple[str, ...] = ("none", "zeros")
"""rsl-rl ``CNN`` padding modes a run may choose (``TrainConfig.cnn_padding``)."""

SCHEDULES: tuple[str, ...] = ("fixed", "adaptive", "linear")
"""Learning-rate schedules a run may choose (``TrainConfig.schedule``)."""

RESUME_FREE_FIELDS: frozenset[str] = frozenset({"max_iterations", "time_budget_s", "checkpoint_interval_iters",
                                                "figure_interval_iters"})
"""Fields a resumed run may change; any other difference is refused."""


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """Everything that defines a training run (the seed included, so a run can be repeated)."""

    seed: int = 0
    """Seed of torch, of the envs' worlds and of rsl-rl's mini-batch shuffling."""
    num_envs: int = 16
    """Parallel simulated envs (paper: 10; 16 gives 256-sample mini-batches)."""
    num_steps_per_env: int = 64
    """Rollout length per env and iteration (paper: 64)."""
    max_iterations: int = 2000
    """PPO iterations of the whole run (paper: 2000); a resumed run may raise it."""
    time_budget_s: float = 0.0
    """Stop after the first iteration that ends past this much training wall time (all resumed
    parts included) and save a final checkpoint; 0 means no limit. A resumed run may change it."""
    reward_coeffs: tuple[str, ...] = ("coll_off_robot=-2.0", "coll_off_handler=-1.0")
    """``term=coefficient`` overrides of the simulator's reward coefficients, for training only
    (term names as in ``milo.sim.TERMS``); see the module docstring for why off-road."""
    terminate_on_collision: bool = True
    """End a training episode at the first wall, obstacle or pedestrian contact of robot or
    handler (``SimConfig.terminate_on``). In the paper's simulator bodies pass through obstacles
    and the episode goes on, so a contact step still earned about +2.9 (speed and outer zone)
    against -2 to -4: collisions were cheap, and a first run's collision-free share stayed at
    9-19 % for 988 iterations. Ending the episode costs the contact the whole future return."""
    pedestrian_give_way_prob: float = 1.0
    """Share of generated pedestrians that step aside in training (``WorldGenConfig.give_way_prob``);
    below 1.0 the policy also meets people who walk blind, the harder held-out variant. Measured:
    continuing milo_cnn_v3 (5 epochs) for 30 min at 0.5 made both variants worse (``policies/README.md``)."""
    obstacle_count_range: tuple[int, int] = (0, 6)
    """Obstacles per generated training world (``WorldGenConfig.obstacle_count_range``); the
    held-out and validation episodes always use the generator's default (0-6)."""
    handler_model: str = "follow"
    """The simulated handler (``SimConfig.handler_model``): ``"follow"`` walks beside the robot where
    there is room and falls in behind where there is not, in worlds that keep the pair a passage;
    ``"rigid"`` is the paper's fixed handler in the paper's worlds, which every shipped policy up to
    milo_cnn_v10 was trained on (``configs/milo_cnn_v10.yaml``)."""
    episode_steps: int = 100
    """Steps per generated training episode (``SimConfig.episode_steps``; 100 = 25 s). Fewer give
    more distinct worlds per labelled frame; the held-out and validation episodes always run 100."""
    obs_size_px: int = 40
    """Side of the image the sim renders and the CNN sees during training (a divisor of 200).
    The exported policy takes the contract's 200 px and samples every (200 / size)-th pixel
    centre inside the network, which is what the sim's coarse render does. 40 px (10 cm/px at
    the 4 m viewport) costs 1.8x less per sample than 50 px and 20x less than 100 px
    (bench/train.py); the robot is still 7 x 3 px and the handler 5 px across."""
    cnn_padding: str = "none"
    """Padding of the paper's CNN layers: ``"none"`` (the paper's table) or ``"zeros"`` (rsl-rl's
    "same"-style padding, kernels and strides unchanged). Unpadded, a 40 px input shrinks to a
    1 x 1 x 64 map (40 -> 9 -> 3 -> 1; 21 x 21 at the paper's 200 px), so where things are in the
    view survives only in the channels; padded it ends in 5 x 5 x 64 (40 -> 10 -> 5 -> 5). Measured
    worse: a 12-min 2-epoch pilot padded had 54.0 % of 500 held-out episodes collision-free
    against 64.0 % unpadded, and 44.5 % vs 53.5 % of 200 validation episodes at equal iterations
    (~478), with 1.5x the update time (``policies/README.md``)."""
    viewport_m: float = 4.0
    """BEV viewport side (the paper trains and deploys at 4 m)."""
    learning_rate: float = 3e-4
    """Initial Adam learning rate (paper 3e-4; rsl-rl default 1e-3)."""
    schedule: str = "fixed"
    """``"fixed"``, ``"adaptive"`` (KL-driven, rsl-rl's default; see the module docstring) or
    ``"linear"``: the rate falls linearly from ``learning_rate`` to 0 at ``max_iterations`` (set
    by milo after each iteration; rsl-rl itself runs it as ``"fixed"``), so a run meant to end on
    ``time_budget_s`` should set ``max_iterations`` to about what the budget fits."""
    desired_kl: float = 0.01
    clip_param: float = 0.2
    num_learning_epochs: int = 3
    """PPO passes over each rollout (paper 5). With 5 the update is ~80 % of an iteration on two
    cores; 3 epochs cost 1.53 s per iteration instead of 2.50 (run medians): after 12 min the
    3-epoch run had 55.0 % of 500 validation episodes collision-free where the 5-epoch run had
    43.0 %, and its best checkpoint 70.2 % against 56.2 % (milo_cnn_v4 and v3, ``policies/README.md``).
    2 epochs learns faster early (64.0 % vs 56.0 % of 500 held-out episodes at 12 min) but reached
    the same plateau in 90 min (best checkpoint 69.4 % of 500 validation episodes), so 3 stays."""
    num_mini_batches: int = 4
    gamma: float = 0.95
    """Discount per 0.25 s policy step (paper 0.99). 0.99 at 4 Hz is a 25 s horizon (rsl-rl's 0.99
    at 50 Hz is 2 s), far beyond the 2.2 s the 4 m BEV shows ahead, and the critic could not fit
    its returns (value loss ~550). 0.95 (5 s): value loss ~50; continuing a plateaued 0.99 run
    with it raised validation collision-free episodes from 29.5 % to 41.0 %, and from scratch it
    reached 40.5 % in 12 min where 0.99 had 33.5 % (200 validation episodes each, seed 2000003)."""
    lam: float = 0.95
    """GAE lambda."""
    entropy_coef: float = 0.01
    value_loss_coef: float = 1.0
    """rsl-rl default; the paper does not list it."""
    max_grad_norm: float = 1.0
    use_clipped_value_loss: bool = False
    """rsl-rl's default (True) clips each value prediction to within ``clip_param`` (0.2) of its
    rollout value. With the paper's per-step rewards (returns ~150) the critic then moves ~0.2
    per iteration and needs hundreds of iterations to reach the returns' scale; off, the value
    loss fell to 136 by iteration 45 where the clipped run was still at 303."""
    init_noise_std: float = 0.5
    """Initial std of the Gaussian policy, in normalised action units (rsl-rl default 1.0)."""
    actor_hidden_dims: tuple[int, ...] = (256, 256, 256)
    """MLP after the CNN (rsl-rl default; the paper does not list it)."""
    critic_hidden_dims: tuple[int, ...] = (256, 256, 256)
    share_cnn_encoder: bool = False
    """Share the CNN weights between actor and critic. rsl-rl still runs the shared encoder once
    per model, so it saves no compute (measured: 2.88 vs 2.96 s per update at 50 px); off keeps
    the value loss from shaping the policy's features."""
    num_threads: int = 2
    """torch intra-op threads (this machine has 2 cores; 1 thread measured 1.9x slower on an idle
    machine). ``milo train`` sets ``OMP_WAIT_POLICY=PASSIVE``: with the cores shared, spinning
    OpenMP threads made an update step 4.8x slower (1071 vs 221 ms per 256-sample mini-batch)."""
    init_encoder: str = ""
    """Encoder file (``milo train --pretrain-encoder``, ``milo.learn.pretrain``) whose CNN weights
    start both the actor's and the critic's CNN of a fresh run; its pretraining wall time counts
    toward this run's. Empty: random CNN weights. Not together with ``init_from``."""
    init_from: str = ""
    """Checkpoint of an earlier run whose networks and optimizer state start this run, under this
    run's (possibly changed) config, e.g. a discount change after a plateau. Its iterations, env
    steps and wall time count toward this run's: the time budget, the metrics and the reported
    training time cover the whole chain. Empty: start from random weights."""
    checkpoint_interval_iters: int = 25
    """Write a checkpoint every this many iterations (and at the end)."""
    figure_interval_iters: int = 10
    """Redraw the live training figure every this many iterations."""

    def __post_init__(self) -> None:
        if self.cnn_padding not in CNN_PADDINGS:
            raise ValueError(f"cnn_padding must be one of {CNN_PADDINGS}, got {self.cnn_padding!r}")
        min_px = MIN_OBS_SIZE_PX if self.cnn_padding == "none" else 1
        if self.obs_size_px < min_px or BEV_SIZE_PX % self.obs_size_px:
            raise ValueError(f"obs_size_px must be a divisor of {BEV_SIZE_PX} of at least {min_px} (the "
                             f"smallest image the CNN fits with padding {self.cnn_padding!r}), got {self.obs_size_px}")
        self.reward_overrides()  # validates names and numbers
        if not 0.0 <= self.pedestrian_give_way_prob <= 1.0:
            raise ValueError(f"pedestrian_give_way_prob must be in [0, 1], got {self.pedestrian_give_way_prob}")
        if self.handler_model not in ("follow", "rigid"):
            raise ValueError(f"handler_model must be 'follow' or 'rigid', got {self.handler_model!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        counts = self.obstacle_count_range
        if len(counts) != 2 or not 0 <= counts[0] <= counts[1]:
            raise ValueError(f"obstacle_count_range must be (low, high) with 0 <= low <= high, got {counts}")
        for name in ("num_envs", "num_steps_per_env", "max_iterations", "num_learning_epochs", "num_mini_batches",
                     "num_threads", "checkpoint_interval_iters", "figure_interval_iters", "episode_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.init_encoder and self.init_from:
            raise ValueError("init_encoder and init_from both set: init_from already brings its networks")
        if (self.num_envs * self.num_steps_per_env) % self.num_mini_batches:
            raise ValueError(f"num_envs * num_steps_per_env ({self.num_envs * self.num_steps_per_env}) must be "
                             f"divisible by num_mini_batches ({self.num_mini_batches})")

    def reward_overrides(self) -> dict[str, float]:
        """``reward_coeffs`` as a dict; ``ValueError`` for unknown terms or malformed entries."""
        from milo.sim.rewards import TERMS

        out = {}
        for item in self.reward_coeffs:
            name, sep, value = item.partition("=")
            if not sep or name not in TERMS:
                raise ValueError(f"reward_coeffs entry {item!r} must be 'term=coefficient' with term in {TERMS}")
            try:
                out[name] = float(value)
            except ValueError as e:
                raise ValueError(f"reward_coeffs entry {item!r}: {value!r} is not a number") from e
        return out

    @property
    def stride_px(self) -> int:
        """Pixel stride from the 200 px contract image to the training resolution."""
        return BEV_SIZE_PX // self.obs_size_px

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples as lists) for checkpoints and metadata."""
        return json_ready(dataclasses.asdict(self))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Inverse of ``to_dict``; unknown keys are an error so typos do not pass."""
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = set(data) - set(known)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields: {sorted(unknown)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        # a run saved before the follower existed trained with the paper's rigid handler
        values.setdefault("handler_model", "rigid")
        return cls(**values)

    def differences(self, other: TrainConfig, ignore: frozenset[str] = RESUME_FREE_FIELDS) -> list[str]:
        """``"field: a -> b"`` for every field that differs, except ``ignore``."""
        a, b = self.to_dict(), other.to_dict()
        return [f"{k}: {a[k]!r} -> {b[k]!r}" for k in a if k not in ignore and a[k] != b[k]]

    def learning_rate_after(self, iteration: int) -> float:
        """The rate for the iteration after ``iteration`` (0-based) under the ``"linear"`` schedule."""
        return self.learning_rate * max(0.0, 1.0 - (iteration + 1) / self.max_iterations)

    def rsl_rl_cfg(self) -> dict[str, Any]:
        """The ``train_cfg`` dict for rsl-rl's ``OnPolicyRunner`` (a fresh copy each call, because
        rsl-rl pops keys out of the dict it is given)."""
        cnn = {**copy.deepcopy(CNN_TABLE), "padding": self.cnn_padding}
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.checkpoint_interval_iters,
            "obs_groups": {"actor": ["bev"], "critic": ["bev"]},
            "logger": "tensorboard",
            "algorithm": {
                "class_name": "PPO",
                "learning_rate": self.learning_rate,
                "schedule": "fixed" if self.schedule == "linear" else self.schedule,
                "desired_kl": self.desired_kl,
                "clip_param": self.clip_param,
                "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches,
                "gamma": self.gamma,
                "lam": self.lam,
                "entropy_coef": self.entropy_coef,
                "value_loss_coef": self.value_loss_coef,
                "max_grad_norm": self.max_grad_norm,
                "use_clipped_value_loss": self.use_clipped_value_loss,
                "share_cnn_encoders": self.share_cnn_encoder,
            },
            "actor": {
                "class_name": "CNNModel",
                "hidden_dims": list(self.actor_hidden_dims),
                "activation": "elu",
                "obs_normalization": False,
                "cnn_cfg": cnn,
                "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": self.init_noise_std},
            },
            "critic": {
                "class_name": "CNNModel",
                "hidden_dims": list(self.critic_hidden_dims),
                "activation": "elu",
                "obs_normalization": False,
                "cnn_cfg": copy.deepcopy(cnn),
            },
        }


def json_ready(value: Any) -> Any:
    """Tuples to lists, recursively, so a dict compares equal to its JSON round trip."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


@dataclass(frozen=True, kw_only=True)
class ExpertConfig(RolloutConfig):
    """Candidate commands and rollout costs of ``PrivilegedExpert`` (the rollouts are
    ``milo.nav.mpc``'s, scored against the world state).

    Measured on 100 validation episodes (seed 2000003, pedestrians giving way), collision-free:
    horizon 8 held throughout 86 %, 10 held 89 %, 12 held 6 then straight 91 %, 12 held 4 then
    straight 93 % (a prototype whose danger-circle patch was cut to the bodies' reach), 94 % for
    the default here; checking every 2nd step of a 12- or 16-step horizon missed thin obstacles
    (79-82 %). The default on the 500 held-out episodes: 93.2 %, blind pedestrians 89.6 %, at
    0.83 m/s (``policies/README.md``).
    """

    inner_danger_cost: float = 2.0
    """Times the occupancy of the paper's inner safety circle (0.6 m around the pair's middle)."""


@dataclass(frozen=True, kw_only=True)
class EncoderPretrainConfig:
    """Supervised pretraining of the policy's CNN (``milo.learn.pretrain``): from the BEV stack,
    foretell whether robot or handler would touch something at look-ahead poses.

    Measured (``policies/README.md``): the paper's CNN at 40 px learns these flags to a held-out
    AUC of 0.986-0.992 in 132 s, where PPO's own CNN is shaped only by the policy gradient; a
    12-min PPO pilot started from it (pretraining included) had 65.8 % of 500 validation episodes
    collision-free, the same set-up from random weights 58.0 %.
    """

    num_envs: int = 192
    """Envs whose worlds feed the training frames (distinct worlds matter more than steps: 48
    envs x 300 steps reached a held-out R^2 of 0.63 on the straight-ahead share, 192 x 300 0.84)."""
    steps_per_env: int = 300
    heldout_envs: int = 32
    """Envs of other worlds whose frames only measure the fit (AUC per flag)."""
    updates: int = 2000
    batch_size: int = 256
    learning_rate: float = 1e-3
    horizons_s: tuple[float, ...] = (0.5, 1.0, 1.5)
    """Look-ahead times at the default walking speed (0.45-1.35 m, inside the BEV's 2 m ahead)."""
    lateral_offsets_m: tuple[float, ...] = (-0.4, 0.0, 0.4)
    """Sideways shifts (body frame, + left) of the look-ahead poses: where a step aside leads."""
    action_noise: float = 0.35
    """Std of the random walk that drives the envs (normalised actions; no policy needed)."""
    action_memory: float = 0.8
    """Each step's action keeps this share of the last, so the walks sweep and do not jitter."""
    seed: int = 17

    def __post_init__(self) -> None:
        for name in ("num_envs", "steps_per_env", "heldout_envs", "updates", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"EncoderPretrainConfig.{name} must be at least 1, got {getattr(self, name)}")
        if not self.horizons_s or any(not t > 0 for t in self.horizons_s) or not self.lateral_offsets_m:
            raise ValueError("EncoderPretrainConfig needs positive horizons_s and at least one lateral offset")

    def to_dict(self) -> dict[str, Any]:
        return json_ready(dataclasses.asdict(self))


TEACHERS: tuple[str, ...] = ("bev_mpc", "privileged")
"""Teachers ``milo.learn.imitate`` can distil."""


@dataclass(frozen=True, kw_only=True)
class ImitationConfig:
    """DAgger schedule and student optimisation."""

    rounds: int = 40
    steps_per_round: int = 128
    """Steps of every env per round (16 envs: 2,048 labelled states)."""
    expert_share_decay: float = 0.5
    """Probability that the teacher, not the student, drives a step: ``decay ** round``."""
    updates_per_round: int = 300
    batch_size: int = 256
    learning_rate: float = 1e-3
    final_lr_ratio: float = 1.0
    """The learning rate falls on a cosine from ``learning_rate`` in round 0 to ``learning_rate x
    final_lr_ratio`` in the last of ``rounds`` (1: constant). Set ``rounds`` to what the time budget
    fits: v8's run asked for 420 rounds, was stopped by its budget after 101 and so ran at 0.88-1.0 of
    the rate throughout; the same recipe with 105 rounds, the cosine run to its end, validated 88.7 %
    against v8's 86.9 % and with 180 rounds (v9) 89.25 % (2,000 episodes; ``imitate`` warns when the
    budget cuts it short)."""
    mirror: bool = False
    """Train on every sampled frame or its left-right mirror (half of each batch, columns flipped,
    lateral and yaw labels negated): the task is mirror-symmetric (the handler walks on either
    side, roads bend either way), so this doubles the distinct frames for free."""
    max_frames: int = 150_000
    """Data set cap (40 px stacks: 14.4 kB each); beyond it the oldest frames are dropped."""
    critic_weight: float = 0.1
    """Weight of the critic's return regression beside the actor's imitation loss; 0 leaves the
    critic untrained (for a policy PPO will not fine-tune) and halves an update's cost (a batch of
    256 at 40 px: 34-40 ms instead of 66-67 ms, medians on this machine)."""
    teacher: str = "bev_mpc"
    """``"bev_mpc"``: ``milo.nav.mpc.BevMPC`` on the student's own BEV (its labels are a function of
    what the student sees); ``"privileged"``: ``PrivilegedExpert`` on the simulator's state."""
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    """The privileged teacher's settings."""
    mpc: BevMPCConfig = field(default_factory=BevMPCConfig)
    """The BEV teacher's settings."""
    teacher_obs_size_px: int = 0
    """Render size the teacher labels from; 0: the student's ``obs_size_px``. An odd multiple of it
    (200 for 40 px) renders the envs at that size and gives the student the centre pixels of each
    block, the same sampling as the exported network's (``milo.learn.network``): the BEV planner's
    labels are then those of its 200 px rollouts (91.4 % of held-out episodes against 90.8 % at
    40 px), at ~1.8x the cost of a round. Measured: ahead of the 40 px labels for the first 12 min
    of v7's recipe, behind after (86-87 % of validation episodes at 30 min; ``policies/README.md``)."""

    regret_weight: float = 0.0
    """Weight of a frame in the imitation loss: ``1 + regret_weight x min(regret, regret_cap)``,
    where regret is how much more the BEV teacher's rollout of the student's own action (at the
    time the frame was collected) costs than its cheapest command (``BevMPC.act_with_regret``):
    the few states where the student's command would run into something count more than the many
    where any sensible command does (0: every frame alike, plain DAgger). Measured (session 11):
    0.05 on v7's recipe learned faster (validation 87.8 / 86.6 % at round 50 against 82.0 / 83.0 %)
    and plateaued no higher; with a wider-berth teacher (clearance 0.4 m, cost 4) it is v8's recipe."""
    regret_cap: float = 100.0
    """Regret (cost units; one predicted contact step costs ``contact_cost`` = 100) beyond which a
    frame weighs no more."""

    def __post_init__(self) -> None:
        for name in ("rounds", "steps_per_round", "updates_per_round", "batch_size", "max_frames"):
            if getattr(self, name) < 1:
                raise ValueError(f"ImitationConfig.{name} must be at least 1, got {getattr(self, name)}")
        if not 0.0 <= self.expert_share_decay <= 1.0:
            raise ValueError(f"ImitationConfig.expert_share_decay must be in [0, 1], got {self.expert_share_decay}")
        if not 0.0 < self.final_lr_ratio <= 1.0:
            raise ValueError(f"ImitationConfig.final_lr_ratio must be in (0, 1], got {self.final_lr_ratio}")
        if self.critic_weight < 0:
            raise ValueError(f"ImitationConfig.critic_weight must be >= 0, got {self.critic_weight}")
        if self.teacher not in TEACHERS:
            raise ValueError(f"ImitationConfig.teacher must be one of {TEACHERS}, got {self.teacher!r}")
        if self.teacher_obs_size_px < 0:
            raise ValueError(f"ImitationConfig.teacher_obs_size_px must be >= 0, got {self.teacher_obs_size_px}")
        if self.regret_weight < 0 or self.regret_cap <= 0:
            raise ValueError(f"ImitationConfig needs regret_weight >= 0 and regret_cap > 0, "
                             f"got {self.regret_weight} and {self.regret_cap}")
        if self.regret_weight > 0 and self.teacher != "bev_mpc":
            raise ValueError(f"ImitationConfig.regret_weight needs the 'bev_mpc' teacher (it scores the student's "
                             f"action with the teacher's rollouts), got teacher {self.teacher!r}")

    def to_dict(self) -> dict[str, Any]:
        return json_ready(dataclasses.asdict(self))
