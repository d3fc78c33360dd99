"""The request loop: read a frame, run the op, write exactly one reply."""

from __future__ import annotations

import os
import platform
import sys
import time
import traceback
from importlib.metadata import version
from typing import Any, BinaryIO, Callable

import gymnasium
import mujoco
import numpy as np

from .env import RenderSettings, TaskEnv, task_names
from .framing import read_frame, write_frame
from .protocol import (
    PROTOCOL_VERSION,
    RequestError,
    array_field,
    choice_field,
    encode_array,
    field,
    int_field,
    pack,
    unpack_request,
)

Reply = dict[str, Any]


class Server:
    """Serves protocol requests from ``inp`` to ``out`` for one env at a time."""

    def __init__(self, inp: BinaryIO, out: BinaryIO) -> None:
        self.inp = inp
        self.out = out
        self.env: TaskEnv | None = None

    def serve(self) -> int:
        """Answer requests until ``close`` or EOF; return the exit status (0)."""
        try:
            while True:
                try:
                    payload = read_frame(self.inp)
                except EOFError as e:
                    print(f"plannable_metaworld: {e}", file=sys.stderr)
                    payload = None
                if payload is None:
                    return 0
                reply, done = self.handle(payload)
                write_frame(self.out, pack(reply))
                if done:
                    return 0
        finally:
            self._close_env()

    def handle(self, payload: bytes) -> tuple[Reply, bool]:
        """Run one request; return the reply and whether it was a successful ``close``."""
        op = None
        try:
            request = unpack_request(payload)
            op = request["op"]
            handler = _HANDLERS.get(op)
            if handler is None:
                raise RequestError(f"unknown op {op!r}; expected one of {', '.join(_HANDLERS)}")
            reply = handler(self, request)
        except RequestError as e:
            return {"ok": False, "kind": "request", "error": str(e)}, False
        except Exception as e:
            traceback.print_exc(file=sys.stderr)
            return {"ok": False, "kind": "env", "error": f"{type(e).__name__}: {e}"}, False
        return {"ok": True, **reply}, op == "close"

    def _close_env(self) -> None:
        if self.env is not None:
            env, self.env = self.env, None
            env.close()

    def _require_env(self, request: dict[str, Any]) -> TaskEnv:
        if self.env is None:
            raise RequestError(f"`{request['op']}` before `make`")
        return self.env

    # Ops ------------------------------------------------------------------

    def op_hello(self, request: dict[str, Any]) -> Reply:
        return {
            "protocol": PROTOCOL_VERSION,
            "python": platform.python_version(),
            "numpy": np.__version__,
            "mujoco": mujoco.__version__,
            "metaworld": version("metaworld"),
            "gymnasium": gymnasium.__version__,
            "gl": os.environ.get("MUJOCO_GL", ""),
        }

    def op_tasks(self, request: dict[str, Any]) -> Reply:
        return {"tasks": task_names()}

    def op_make(self, request: dict[str, Any]) -> Reply:
        task = field(request, "task", str, "a task name without -v3")
        render = _render_settings(request)
        self._close_env()
        self.env = TaskEnv(task, render)
        return {"render": self.env.render_info}

    def op_reset(self, request: dict[str, Any]) -> Reply:
        env = self._require_env(request)
        seed = int_field(request, "seed", 0, 2**32)
        render = field(request, "render", bool, "a bool")
        if render:
            env.require_rendering("reset")
        reply = {"obs": encode_array(env.reset(seed), "f8")}
        if render:
            reply["frame"] = encode_array(env.render(), "u1")
        return reply

    def op_step(self, request: dict[str, Any]) -> Reply:
        env = self._require_env(request)
        actions = array_field(request, "actions", "f4", (None, 4))
        frames_mode = choice_field(request, "render", ("none", "last", "all"))
        obs, reward, success, truncated, frames = env.step(actions, frames_mode)
        reply = {
            "obs": encode_array(obs, "f8"),
            "reward": encode_array(reward, "f8"),
            "success": encode_array(success, "u1"),
            "truncated": bool(truncated),
        }
        if frames is not None:
            reply["frames"] = encode_array(frames, "u1")
        return reply

    def op_render(self, request: dict[str, Any]) -> Reply:
        return {"frame": encode_array(self._require_env(request).render(), "u1")}

    def op_expert_action(self, request: dict[str, Any]) -> Reply:
        return {"action": encode_array(self._require_env(request).expert_action(), "f4")}

    def op_get_state(self, request: dict[str, Any]) -> Reply:
        return {"state": self._require_env(request).get_state()}

    def op_set_state(self, request: dict[str, Any]) -> Reply:
        env = self._require_env(request)
        blob = field(request, "state", bytes, "a bin blob from `get_state`")
        return {"obs": encode_array(env.set_state(blob), "f8")}

    def op_branch(self, request: dict[str, Any]) -> Reply:
        env = self._require_env(request)
        actions = array_field(request, "actions", "f4", (None, None, 4))
        success = field(request, "success", bool, "a bool")
        start = time.perf_counter()
        states, flags = env.branch(actions, success)
        reply = {"states": encode_array(states, "f8"), "seconds": time.perf_counter() - start}
        if flags is not None:
            reply["success"] = encode_array(flags, "u1")
        return reply

    def op_bench(self, request: dict[str, Any]) -> Reply:
        env = self._require_env(request)
        steps = int_field(request, "steps", 1)
        render = field(request, "render", bool, "a bool")
        return {"seconds": env.bench(steps, render)}

    def op_close(self, request: dict[str, Any]) -> Reply:
        return {}


_HANDLERS: dict[str, Callable[[Server, dict[str, Any]], Reply]] = {
    name.removeprefix("op_"): method
    for name, method in vars(Server).items()
    if name.startswith("op_")
}


def _render_settings(request: dict[str, Any]) -> RenderSettings | None:
    """Parse ``make``'s ``render`` field: nil or {width, height, camera, fast}."""
    if request.get("render", ...) is None:
        return None
    render = field(request, "render", dict, "nil or a map {width, height, camera, fast}")
    sub = {**render, "op": "make"}
    try:
        return RenderSettings(
            width=int_field(sub, "width", 1),
            height=int_field(sub, "height", 1),
            camera=field(sub, "camera", str, "a camera name"),
            fast=field(sub, "fast", bool, "a bool"),
        )
    except RequestError as e:
        raise RequestError(f"{e} (in field `render`)") from None
