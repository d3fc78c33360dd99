"""Framing, the array codec, request checks, and the worker process end to end."""

from __future__ import annotations

import io
import os
import struct
import subprocess
import sys
from pathlib import Path

import msgpack
import numpy as np
import pytest

from plannable_metaworld.framing import import_error_payload, read_frame, write_frame
from plannable_metaworld.protocol import (
    RequestError,
    array_field,
    choice_field,
    encode_array,
    field,
    int_field,
    unpack_request,
)

PACKAGE_ROOT = Path(__file__).resolve().parents[1]


class Trickle(io.RawIOBase):
    """A stream that hands out at most one byte per read, like a slow pipe."""

    def __init__(self, data: bytes) -> None:
        self._data = io.BytesIO(data)

    def readable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        return self._data.read(min(n, 1))


def test_frames_round_trip_through_short_reads():
    out = io.BytesIO()
    write_frame(out, b"hello")
    write_frame(out, b"")
    assert out.getvalue()[:4] == struct.pack("<I", 5)
    stream = Trickle(out.getvalue())
    assert read_frame(stream) == b"hello"
    assert read_frame(stream) == b""
    assert read_frame(stream) is None


@pytest.mark.parametrize("data", [b"\x05\x00", b"\x05\x00\x00\x00abc"])
def test_eof_inside_a_frame(data):
    with pytest.raises(EOFError):
        read_frame(io.BytesIO(data))


@pytest.mark.parametrize("length", [3, 31, 32, 255, 256, 70000])
def test_hand_built_import_error_is_valid_msgpack(length):
    message = "x" * (length - 1) + "é"
    assert msgpack.unpackb(import_error_payload(message)) == {
        "ok": False,
        "kind": "import",
        "error": message,
    }


def test_arrays_round_trip():
    obs = np.arange(6, dtype=np.float64).reshape(2, 3)
    encoded = encode_array(obs, "f8")
    assert encoded["shape"] == [2, 3] and len(encoded["data"]) == 48
    request = msgpack.unpackb(msgpack.packb({"op": "x", "a": encoded}), raw=False)
    assert np.array_equal(array_field(request, "a", "f8", (None, 3)), obs)
    flipped = np.flip(np.arange(12, dtype=np.uint8).reshape(2, 2, 3), (0, 1))
    assert encode_array(flipped, "u1")["data"] == np.ascontiguousarray(flipped).tobytes()


@pytest.mark.parametrize(
    "value, message",
    [
        (None, "needs field `a`"),
        ({"dtype": "f8", "shape": [1, 4], "data": bytes(32)}, "got dtype 'f8'"),
        ({"dtype": "f4", "shape": [1, 3], "data": bytes(12)}, r"got shape \[1, 3\]"),
        ({"dtype": "f4", "shape": [0, 4], "data": b""}, r"got shape \[0, 4\]"),
        ({"dtype": "f4", "shape": [4], "data": bytes(16)}, r"got shape \[4\]"),
        ({"dtype": "f4", "shape": [1, 4], "data": bytes(15)}, "must be 16 bytes"),
        ([1, 2, 3, 4], "a map with dtype, shape, data"),
    ],
)
def test_array_field_errors_name_the_field(value, message):
    request = {"op": "step"} if value is None else {"op": "step", "a": value}
    with pytest.raises(RequestError, match=message) as caught:
        array_field(request, "a", "f4", (None, 4))
    assert "`step`" in str(caught.value) and "`a`" in str(caught.value)


def test_scalar_fields():
    request = {"op": "reset", "seed": 7, "flag": True, "mode": "all"}
    assert int_field(request, "seed", 0, 10) == 7
    assert field(request, "flag", bool, "a bool") is True
    assert choice_field(request, "mode", ("none", "all")) == "all"
    with pytest.raises(RequestError, match="must be an int"):
        int_field(request, "flag", 0)
    with pytest.raises(RequestError, match=r"an int in \[0, 5\)"):
        int_field(request, "seed", 0, 5)
    with pytest.raises(RequestError, match='one of "none", "last"'):
        choice_field(request, "mode", ("none", "last"))
    with pytest.raises(RequestError, match="needs field `steps`"):
        int_field(request, "steps", 1)


@pytest.mark.parametrize("payload", [b"\xc1", msgpack.packb([1, 2]), msgpack.packb({"op": 3})])
def test_malformed_requests(payload):
    with pytest.raises(RequestError):
        unpack_request(payload)


# The worker process ----------------------------------------------------------


class Worker:
    """A tiny client that frames requests to ``python -m plannable_metaworld``.

    ``extra_path`` goes first on PYTHONPATH (to shadow a package with a fake).
    """

    def __init__(self, extra_path: Path | None = None) -> None:
        paths = ([str(extra_path)] if extra_path else []) + [str(PACKAGE_ROOT)]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(paths))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "plannable_metaworld"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
        )

    def call(self, **request) -> dict:
        payload = msgpack.packb(request, use_bin_type=True)
        self.proc.stdin.write(struct.pack("<I", len(payload)) + payload)
        self.proc.stdin.flush()
        reply = read_frame(self.proc.stdout)
        assert reply is not None, self.proc.stderr.read().decode()
        return msgpack.unpackb(reply, raw=False)

    def wait(self) -> int:
        self.proc.stdin.close()
        code = self.proc.wait(timeout=30)
        self.proc.stderr.close()
        self.proc.stdout.close()
        return code


def decode(array: dict) -> np.ndarray:
    return np.frombuffer(array["data"], dtype=array["dtype"]).reshape(array["shape"])


def f4(array) -> dict:
    return encode_array(np.asarray(array), "f4")


def test_worker_end_to_end():
    worker = Worker()
    hello = worker.call(op="hello")
    assert hello["ok"] and hello["protocol"] == 1 and hello["metaworld"] == "3.1.1"
    assert len(worker.call(op="tasks")["tasks"]) == 50
    assert worker.call(op="reset", seed=1, render=False)["kind"] == "request"
    assert "unknown op" in worker.call(op="fly")["error"]

    render = {"width": 32, "height": 32, "camera": "corner", "fast": True}
    made = worker.call(op="make", task="push", render=render)
    assert made["render"]["flip"] == "both" and made["render"]["offsamples"] == 0
    reset = worker.call(op="reset", seed=10000, render=True)
    assert decode(reset["obs"]).shape == (39,) and decode(reset["frame"]).shape == (32, 32, 3)
    action = decode(worker.call(op="expert_action")["action"])
    assert action.dtype == np.float32 and action.shape == (4,)

    state = worker.call(op="get_state")["state"]
    stepped = worker.call(op="step", actions=f4([action] * 3), render="last")
    assert decode(stepped["obs"]).shape == (3, 39) and decode(stepped["frames"]).shape == (1, 32, 32, 3)
    assert decode(stepped["success"]).dtype == np.uint8 and stepped["truncated"] is False
    bad = worker.call(op="step", actions=encode_array(np.zeros((3, 4)), "f8"), render="none")
    assert bad["kind"] == "request" and "actions" in bad["error"]

    assert np.array_equal(decode(worker.call(op="set_state", state=state)["obs"]), decode(reset["obs"]))
    branch = worker.call(op="branch", actions=f4([[action] * 3] * 2), success=False)
    assert np.array_equal(decode(branch["states"])[0], decode(stepped["obs"])[:, :7])
    assert "success" not in branch
    assert branch["seconds"] > 0
    assert worker.call(op="bench", steps=10, render=True)["seconds"] > 0
    assert worker.call(op="close") == {"ok": True}
    assert worker.wait() == 0


def test_worker_exits_0_on_eof():
    worker = Worker()
    assert worker.call(op="tasks")["ok"]
    assert worker.wait() == 0


def test_worker_reports_a_missing_package(tmp_path):
    fake = tmp_path / "metaworld"
    fake.mkdir()
    (fake / "__init__.py").write_text("import packaging_that_is_not_there\n")
    worker = Worker(extra_path=tmp_path)
    reply = worker.call(op="hello")
    assert reply["ok"] is False and reply["kind"] == "import"
    assert reply["error"].startswith("packaging_that_is_not_there is not installed in ")
    assert "make setup" in reply["error"]
    assert worker.wait() == 3
