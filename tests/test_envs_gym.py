"""Gymnasium's API for one arm: check_env on every registered id, spaces, seeding, errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from neuromotor.envs.gym import ENV_IDS, GymArmEnv, register_envs  # noqa: E402
from neuromotor.envs.tasks import DelayedCenterOut  # noqa: E402


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_check_env_passes_on_every_registered_env(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        # Gymnasium warns about unbounded observation boxes; the senses have no hard bounds
        warnings.filterwarnings("ignore", message=".*Box observation space.*infinity")
        check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space == gym.spaces.Box(0.0, 1.0, (9,), np.float32)
    env.close()


def test_register_is_idempotent_and_lists_the_ids():
    assert register_envs() == tuple(ENV_IDS)
    assert set(ENV_IDS) <= set(gym.registry)


def test_episode_numpy_in_and_out_and_seeding():
    env = GymArmEnv(DelayedCenterOut(duration_s=0.4))
    o1, info = env.reset(seed=7)
    o2, _ = env.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    assert o1.dtype == np.float32 and o1.shape == env.observation_space.shape
    assert info["hand"].shape == (2,)
    steps, truncated = 0, False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert isinstance(reward, float) and reward <= 0.0 and not terminated
    assert steps == env.env.n_steps == 40


@pytest.mark.parametrize(
    ("action", "match"),
    [(np.zeros(8, np.float32), r"shape \(9,\)"), (np.full(9, 2.0, np.float32), r"in \[0, 1\]")],
)
def test_bad_actions_are_refused(action, match):
    env = GymArmEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_one_arm_only():
    env = GymArmEnv()
    with pytest.raises(ValueError, match="batch_size must be 1"):
        env.reset(options={"batch_size": 4})
    with pytest.raises(ValueError, match="float32 on the CPU"):
        GymArmEnv(device="cpu")
