"""The Meta-World wrapper: seeding, stepping, state blobs, branch rollouts, frames."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import msgpack
import numpy as np
import pytest

from plannable_metaworld.env import RenderSettings, TaskEnv, task_names
from plannable_metaworld.protocol import RequestError

PROTOCOL_TASKS = [
    "assembly", "button-press-topdown", "coffee-button", "dial-turn", "door-close",
    "door-open", "drawer-close", "drawer-open", "faucet-open", "handle-press",
    "pick-place", "plate-slide", "reach", "window-open", "handle-pull", "push",
    "faucet-close", "plate-slide-side", "handle-press-side", "button-press",
    "soccer", "lever-pull", "hammer", "basketball",
]  # fmt: skip


@pytest.fixture
def make():
    """Build TaskEnvs and close them all after the test."""
    envs = []

    def build(task: str, render: RenderSettings | None = None) -> TaskEnv:
        envs.append(TaskEnv(task, render))
        return envs[-1]

    yield build
    for env in envs:
        env.close()


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Bitwise equality (NaN-safe, -0.0 distinct from 0.0)."""
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def expert_steps(env: TaskEnv, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Take ``n`` expert steps one at a time; return actions, obs, rewards, successes."""
    actions, obs, rewards, successes = [], [], [], []
    for _ in range(n):
        action = env.expert_action()
        o, r, s, _, _ = env.step(action[None], "none")
        actions.append(action)
        obs.append(o[0])
        rewards.append(r[0])
        successes.append(s[0])
    return np.array(actions), np.array(obs), np.array(rewards), np.array(successes)


def test_task_names():
    names = task_names()
    assert len(names) == 50 and set(PROTOCOL_TASKS) <= set(names)
    assert names[0] == "assembly" and not any(n.endswith("-v3") for n in names)


def test_unknown_task():
    with pytest.raises(RequestError, match="unknown task"):
        TaskEnv("no-such-task", None)


@pytest.mark.parametrize("task", ["door-open", "pick-place", "push"])
def test_reset_is_a_function_of_the_seed(make, task):
    fresh = make(task).reset(10000)
    assert fresh.shape == (39,) and fresh.dtype == np.float64
    assert np.any(fresh[36:39] != 0), "the goal must be observable"
    used = make(task)
    used.reset(10001)
    expert_steps(used, 5)
    first = used.reset(10000)
    again = used.reset(10000)
    assert same_bits(first, fresh) and same_bits(again, fresh)
    assert not np.array_equal(used.reset(10001), fresh)


def test_global_numpy_rng_is_left_alone(make):
    env = make("reach")
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    env.reset(10000)
    assert np.random.random() == expected


def test_requests_out_of_order(make):
    env = make("reach")
    for call in (env.expert_action, env.get_state, lambda: env.step(np.zeros((1, 4), np.float32), "none")):
        with pytest.raises(RequestError, match="before the first `reset`"):
            call()
    env.reset(0)
    with pytest.raises(RequestError, match="render: nil"):
        env.step(np.zeros((1, 4), np.float32), "last")
    with pytest.raises(RequestError, match="render: nil"):
        env.render()


def test_step_outputs_and_the_500_step_limit(make):
    env = make("reach")
    env.reset(10000)
    zeros = np.zeros((499, 4), dtype=np.float32)
    obs, reward, success, truncated, frames = env.step(zeros, "none")
    assert obs.shape == (499, 39) and reward.shape == (499,) and success.dtype == np.uint8
    assert not truncated and frames is None
    with pytest.raises(RequestError, match="500-step limit"):
        env.step(zeros[:2], "none")
    assert env.env.curr_path_length == 499, "a refused request must not step"
    *_, truncated, _ = env.step(zeros[:1], "none")
    assert truncated
    with pytest.raises(RequestError, match="500-step limit"):
        env.step(zeros[:1], "none")
    assert env.reset(10000).shape == (39,)


def test_expert_action_is_float32(make):
    env = make("door-open")
    obs = env.reset(10000)
    action = env.expert_action()
    assert action.shape == (4,) and action.dtype == np.float32
    assert same_bits(env.obs, obs), "the policy must get a copy"


@pytest.mark.parametrize("task", PROTOCOL_TASKS)
def test_set_state_replays_bit_exactly(make, task):
    env = make(task)
    env.reset(10000)
    expert_steps(env, 20)
    blob = env.get_state()
    obs_at_blob = env.obs.copy()
    actions, obs, rewards, successes = expert_steps(env, 15)
    assert same_bits(env.set_state(blob), obs_at_blob)
    replay, replay_rewards, replay_successes, _, _ = env.step(actions, "none")
    assert same_bits(replay, obs)
    assert same_bits(replay_rewards, rewards) and same_bits(replay_successes, successes)


def test_set_state_across_episodes(make):
    env = make("pick-place")
    env.reset(10000)
    expert_steps(env, 10)
    blob = env.get_state()
    actions, obs, _, _ = expert_steps(env, 10)
    env.reset(10001)
    expert_steps(env, 3)
    env.set_state(blob)
    assert same_bits(env.step(actions, "none")[0], obs)


def test_set_state_rejects_foreign_blobs(make):
    reach, push = make("reach"), make("push")
    reach.reset(0)
    push.reset(0)
    with pytest.raises(RequestError, match="from task 'reach'"):
        push.set_state(reach.get_state())
    for junk in (b"\x01\x02", msgpack.packb({"task": "push"})):
        with pytest.raises(RequestError, match="not a blob"):
            push.set_state(junk)


@pytest.mark.parametrize("task", ["door-open", "pick-place", "soccer", "push", "assembly"])
def test_branch_matches_plain_stepping(make, task):
    env = make(task)
    env.reset(10000)
    expert_steps(env, 10)
    blob = env.get_state()
    expert, *_ = expert_steps(env, 12)
    env.set_state(blob)
    rng = np.random.default_rng(1)
    candidates = np.stack([expert, rng.uniform(-1, 1, (12, 4)), -expert]).astype(np.float32)

    lean, none = env.branch(candidates, success=False)
    assert none is None and lean.shape == (3, 12, 7)
    assert env.get_state() == blob, "branch must leave the env as it was"
    full, flags = env.branch(candidates, success=True)
    assert same_bits(lean, full) and flags.shape == (3, 12) and flags.dtype == np.uint8
    assert env.get_state() == blob

    for i, actions in enumerate(candidates):
        env.set_state(blob)
        obs, _, success, _, _ = env.step(actions, "none")
        assert same_bits(obs[:, :7], lean[i])
        assert same_bits(success, flags[i])


def test_branch_respects_the_step_limit(make):
    env = make("reach")
    env.reset(0)
    env.step(np.zeros((495, 4), np.float32), "none")
    with pytest.raises(RequestError, match="500-step limit"):
        env.branch(np.zeros((2, 6, 4), np.float32), success=False)
    assert env.branch(np.zeros((2, 5, 4), np.float32), success=False)[0].shape == (2, 5, 7)


def test_bench_restores_state(make):
    env = make("reach")
    env.reset(10000)
    expert_steps(env, 3)
    blob = env.get_state()
    assert env.bench(600, render=False) > 0
    assert env.get_state() == blob


def test_render_fast_frames(make):
    env = make("door-open", RenderSettings(width=64, height=48, camera="corner", fast=True))
    assert env.render_info == {
        "width": 64, "height": 48, "camera": "corner", "fast": True,
        "offsamples": 0, "shadows": False, "reflections": False, "flip": "both",
    }  # fmt: skip
    env.reset(10000)
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.flags.c_contiguous and frame.std() > 10, "the frame must show the scene"
    _, _, _, _, frames = env.step(np.zeros((2, 4), np.float32), "all")
    assert frames.shape == (2, 48, 64, 3)
    _, _, _, _, frames = env.step(np.zeros((2, 4), np.float32), "last")
    assert frames.shape == (1, 48, 64, 3)


def test_a_closed_env_does_not_blank_the_next_one(make):
    settings = RenderSettings(width=32, height=32, camera="corner", fast=True)
    old = TaskEnv("reach", settings)
    old.reset(0)
    old.render()
    old.close()
    new = make("reach", settings)
    new.reset(0)
    del old  # dropped only after the next env made its GL context
    assert new.render().std() > 10


def test_render_default_settings_and_bad_camera(make):
    env = make("reach", RenderSettings(width=32, height=32, camera="topview", fast=False))
    info = env.render_info
    assert info["offsamples"] > 0 and info["shadows"] and info["flip"] == "none"
    with pytest.raises(RequestError, match="camera 'nope'"):
        make("reach", RenderSettings(width=32, height=32, camera="nope", fast=True))
