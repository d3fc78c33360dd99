"""One Meta-World v3 task, driven the way docs/worker-protocol.md specifies.

The raw env class is used directly (no gymnasium wrappers hold state), with the
goal observable as in MT1. Seeding, state blobs and the lean branch step follow
the measured facts in METAWORLD.md.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import msgpack
import mujoco
import numpy as np
from metaworld.env_dict import ALL_V3_ENVIRONMENTS
from metaworld.policies import ENV_POLICY_MAP

from .protocol import RequestError

_STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
_FLIPS = {"corner": "both"}
"""Cameras whose image needs flipping to stand upright (corner is mounted upside down)."""


def task_names() -> list[str]:
    """The 50 v3 task names without the ``-v3`` suffix, in registry order."""
    return [name.removesuffix("-v3") for name in ALL_V3_ENVIRONMENTS]


@dataclass(frozen=True)
class RenderSettings:
    """What ``make`` asked for: frame size, camera name, fast scene settings."""

    width: int
    height: int
    camera: str
    fast: bool


@dataclass(frozen=True)
class _Snapshot:
    """Everything a step changes: MuJoCo's integration state plus Python fields."""

    seed: int
    physics: np.ndarray
    curr_path_length: int
    prev_obs: np.ndarray
    last_stable_obs: np.ndarray | None
    sim_exception: bool
    obs: np.ndarray


def _to_bin(array: np.ndarray | None) -> bytes | None:
    """float64 array -> little-endian bytes (None stays None)."""
    return None if array is None else np.asarray(array, dtype="<f8").tobytes()


def _from_bin(data: bytes) -> np.ndarray:
    """Little-endian float64 bytes -> a writable array (TypeError unless bytes)."""
    if not isinstance(data, bytes):
        raise TypeError(f"expected bytes, got {type(data).__name__}")
    return np.frombuffer(data, dtype="<f8").copy()


class TaskEnv:
    """A Meta-World v3 env plus its scripted expert, with the protocol's operations.

    Operations that need an episode raise :class:`RequestError` before the
    first :meth:`reset`.
    """

    def __init__(self, task: str, render: RenderSettings | None) -> None:
        """Build the raw env class for ``task`` (name without ``-v3``)."""
        name = f"{task}-v3"
        if name not in ALL_V3_ENVIRONMENTS:
            raise RequestError(f"unknown task {task!r}; the `tasks` op lists the 50 names")
        self.task = task
        if render is None:
            env = ALL_V3_ENVIRONMENTS[name]()
        else:
            env = ALL_V3_ENVIRONMENTS[name](
                render_mode="rgb_array",
                camera_name=render.camera,
                width=render.width,
                height=render.height,
            )
        self.env = env
        # The goal-observable setup of metaworld's _create_observable_goal_envs.
        env._partially_observable = False
        del env.sawyer_observation_space  # a cached_property: recomputed with goal bounds
        env._set_task_called = True
        # Reset vectors come from the env's own seeded generator (see reset()).
        env._freeze_rand_vec = False
        env.seeded_rand_vec = True
        self.policy = ENV_POLICY_MAP[name]()
        self.seed: int | None = None
        self.obs: np.ndarray | None = None
        self.render_info: dict[str, Any] | None = None
        self._flip = "none"
        if render is not None:
            self._flip = _FLIPS.get(render.camera, "none")
            try:
                self._setup_rendering(render)
            except BaseException:
                self.close()
                raise

    def _setup_rendering(self, render: RenderSettings) -> None:
        """Create the offscreen viewer now, with the fast settings if asked."""
        model = self.env.model
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, render.camera) < 0:
            cameras = ", ".join(model.camera(i).name for i in range(model.ncam))
            raise RequestError(
                f"`make`: camera {render.camera!r} is not in the model (it has {cameras})"
            )
        if render.fast:
            model.vis.quality.offsamples = 0  # read when the GL context is created
        flags = self.env.mujoco_renderer._get_viewer("rgb_array").scn.flags
        if render.fast:
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.render_info = {
            "width": render.width,
            "height": render.height,
            "camera": render.camera,
            "fast": render.fast,
            "offsamples": int(model.vis.quality.offsamples),
            "shadows": bool(flags[mujoco.mjtRndFlag.mjRND_SHADOW]),
            "reflections": bool(flags[mujoco.mjtRndFlag.mjRND_REFLECTION]),
            "flip": self._flip,
        }

    def close(self) -> None:
        """Close the env and drop the viewer at once.

        gymnasium's viewer frees its EGL context again when it is collected,
        and that second free releases whatever context is current by then: if
        the viewer outlived this call, a later env's frames would come out
        black. Dropping the renderer's references collects it here.
        """
        renderer = self.env.mujoco_renderer
        self.env.close()
        renderer._viewers.clear()
        renderer.viewer = None

    # Episodes ------------------------------------------------------------

    def reset(self, seed: int) -> np.ndarray:
        """Start the episode that is a pure function of ``(task, seed)``.

        ``seed`` must be in [0, 2**32) (numpy's global seeding range).
        """
        env = self.env
        env.seed(seed)
        saved = np.random.get_state()
        np.random.seed(seed)
        try:
            obs, _ = env.reset()
        finally:
            np.random.set_state(saved)
        self.seed = seed
        self.obs = obs
        return obs

    def _require_episode(self, op: str) -> None:
        if self.obs is None:
            raise RequestError(f"`{op}` before the first `reset`")

    def require_rendering(self, op: str) -> None:
        """Refuse a request for frames from an env made with ``render: nil``."""
        if self.render_info is None:
            raise RequestError(f"`{op}` asks for frames, but `make` was given `render: nil`")

    def _require_steps_left(self, op: str, n: int) -> None:
        env = self.env
        if env.curr_path_length + n > env.max_path_length:
            raise RequestError(
                f"`{op}`: {n} step(s) from step {env.curr_path_length} would pass the "
                f"env's {env.max_path_length}-step limit; `reset` first"
            )

    def step(
        self, actions: np.ndarray, frames: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, np.ndarray | None]:
        """Step once per row of ``actions`` (float32[n, 4]).

        ``frames`` is "none", "last" or "all". The whole request is refused
        if it would pass the env's 500-step limit.

        Returns:
            obs f8[n, 39], reward f8[n], success u1[n], truncated, frames or None.
        """
        self._require_episode("step")
        self._require_steps_left("step", len(actions))
        if frames != "none":
            self.require_rendering("step")
        n = len(actions)
        obs = np.empty((n, 39))
        reward = np.empty(n)
        success = np.empty(n, dtype=np.uint8)
        images = [] if frames != "none" else None
        truncated = False
        for i, action in enumerate(actions):
            obs[i], reward[i], _, truncated, info = self.env.step(action)
            success[i] = bool(info["success"])
            if frames == "all" or (frames == "last" and i == n - 1):
                images.append(self.render())
        self.obs = obs[-1].copy()
        return obs, reward, success, truncated, None if images is None else np.stack(images)

    def render(self) -> np.ndarray:
        """The current frame, upright, as a contiguous uint8[H, W, 3]."""
        self.require_rendering("render")
        image = self.env.render()
        if self._flip == "both":
            image = np.flip(image, (0, 1))
        return np.ascontiguousarray(image)

    def expert_action(self) -> np.ndarray:
        """The scripted policy's action for the latest observation, float32[4]."""
        self._require_episode("expert_action")
        return np.asarray(self.policy.get_action(self.obs.copy()), dtype=np.float32)

    # State ----------------------------------------------------------------

    def _snapshot(self) -> _Snapshot:
        env = self.env
        physics = np.empty(mujoco.mj_stateSize(env.model, _STATE_SPEC))
        mujoco.mj_getState(env.model, env.data, physics, _STATE_SPEC)
        last = env._last_stable_obs
        return _Snapshot(
            seed=self.seed,
            physics=physics,
            curr_path_length=env.curr_path_length,
            prev_obs=env._prev_obs.copy(),
            last_stable_obs=None if last is None else last.copy(),
            sim_exception=env._did_see_sim_exception,
            obs=self.obs.copy(),
        )

    def _restore(self, snap: _Snapshot) -> None:
        """Restore a snapshot of this episode: set state, mj_forward, set state again."""
        env = self.env
        mujoco.mj_setState(env.model, env.data, snap.physics, _STATE_SPEC)
        mujoco.mj_forward(env.model, env.data)
        mujoco.mj_setState(env.model, env.data, snap.physics, _STATE_SPEC)
        env.curr_path_length = snap.curr_path_length
        env._prev_obs = snap.prev_obs.copy()
        env._last_stable_obs = None if snap.last_stable_obs is None else snap.last_stable_obs.copy()
        env._did_see_sim_exception = snap.sim_exception
        self.obs = snap.obs.copy()

    def get_state(self) -> bytes:
        """The current state as an opaque msgpack blob."""
        self._require_episode("get_state")
        snap = self._snapshot()
        return msgpack.packb(
            {
                "task": self.task,
                "seed": snap.seed,
                "physics": snap.physics.tobytes(),
                "curr_path_length": snap.curr_path_length,
                "prev_obs": _to_bin(snap.prev_obs),
                "last_stable_obs": _to_bin(snap.last_stable_obs),
                "sim_exception": snap.sim_exception,
                "obs": _to_bin(snap.obs),
            },
            use_bin_type=True,
        )

    def set_state(self, blob: bytes) -> np.ndarray:
        """Restore a :meth:`get_state` blob; return the observation current then.

        A blob from another episode of this task is honoured by first resetting
        to that episode's seed (reset also rewrites model fields such as object
        and goal positions, which the integration state does not hold).
        """
        try:
            fields = msgpack.unpackb(blob, raw=False)
            task = fields["task"]
            snap = _Snapshot(
                seed=fields["seed"],
                physics=_from_bin(fields["physics"]),
                curr_path_length=fields["curr_path_length"],
                prev_obs=_from_bin(fields["prev_obs"]),
                last_stable_obs=(
                    None if fields["last_stable_obs"] is None else _from_bin(fields["last_stable_obs"])
                ),
                sim_exception=fields["sim_exception"],
                obs=_from_bin(fields["obs"]),
            )
        except Exception:
            raise RequestError("`set_state`: field `state` is not a blob from `get_state`") from None
        if task != self.task:
            raise RequestError(f"`set_state`: the blob is from task {task!r}, this env is {self.task!r}")
        if (
            snap.physics.size != mujoco.mj_stateSize(self.env.model, _STATE_SPEC)
            or snap.prev_obs.size != 18
            or snap.obs.size != 39
        ):
            raise RequestError("`set_state`: the blob's arrays have the wrong sizes")
        if snap.seed != self.seed:
            self.reset(snap.seed)
        self._restore(snap)
        return self.obs

    # Branch rollouts and benchmark --------------------------------------------

    def _lean_step(self, action: np.ndarray) -> np.ndarray:
        """``env.step`` without ``evaluate_state``: the same observation, no reward.

        Mirrors SawyerXYZEnv.step line for line up to the clipped observation,
        so the env's Python state ends up as ``step`` would leave it.
        """
        env = self.env
        env.set_xyz_action(action[:3])
        env.do_simulation([action[-1], -action[-1]], n_frames=env.frame_skip)
        env.curr_path_length += 1
        for site in env._target_site_config:
            env._set_pos_site(*site)
        if env._did_see_sim_exception:
            return env._last_stable_obs
        mujoco.mj_forward(env.model, env.data)
        space = env.sawyer_observation_space
        env._last_stable_obs = np.clip(
            env._get_obs(), a_max=space.high, a_min=space.low, dtype=np.float64
        )
        return env._last_stable_obs

    def branch(self, actions: np.ndarray, success: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Roll out each candidate of float32[N, T, 4] from the current state.

        Returns:
            states f8[N, T, 7] (obs[0:7] after every action) and, when
            ``success`` is true, u1[N, T] success flags (else None). The env is
            restored to its state before the call.
        """
        self._require_episode("branch")
        n, t, _ = actions.shape
        self._require_steps_left("branch", t)
        states = np.empty((n, t, 7))
        flags = np.zeros((n, t), dtype=np.uint8) if success else None
        snap = self._snapshot()
        for i in range(n):
            try:
                for j in range(t):
                    if success:
                        obs, _, _, _, info = self.env.step(actions[i, j])
                        flags[i, j] = bool(info["success"])
                    else:
                        obs = self._lean_step(actions[i, j])
                    states[i, j] = obs[:7]
            finally:
                self._restore(snap)
        return states, flags

    def bench(self, steps: int, render: bool) -> float:
        """Seconds spent in ``steps`` calls of ``env.step`` (plus a render each).

        Actions are uniform in [-1, 1] from a generator seeded with 0. The env
        is reset to the current episode's seed (untimed) whenever the 500-step
        limit is reached, and restored to its prior state at the end.
        """
        self._require_episode("bench")
        if render:
            self.require_rendering("bench")
        actions = np.random.default_rng(0).uniform(-1, 1, (steps, 4)).astype(np.float32)
        env = self.env
        snap = self._snapshot()
        seconds = 0.0
        done = 0
        try:
            while done < steps:
                if env.curr_path_length >= env.max_path_length:
                    self.reset(snap.seed)
                chunk = actions[done : done + env.max_path_length - env.curr_path_length]
                start = time.perf_counter()
                for action in chunk:
                    env.step(action)
                    if render:
                        self.render()
                seconds += time.perf_counter() - start
                done += len(chunk)
        finally:
            self._restore(snap)
        return seconds
