"""The real openpi wheels as loopback peers for tests/openpi_peers.rs.

    python openpi_peer.py serve PORT   openpi_server.WebsocketPolicyServer on
                                       127.0.0.1:PORT with PeerPolicy; prints
                                       "ready PORT" once /healthz answers
    python openpi_peer.py client PORT  openpi_client's WebsocketClientPolicy
                                       against ws://127.0.0.1:PORT; prints one
                                       JSON line for the Rust test to check

PeerPolicy's actions match tests/common/mod.rs::expected_actions:
row i = (i + 1) * state + 0.5, for i in 0..3.
"""

import http.client
import json
import sys
import threading
import time

import numpy as np
from openpi_client import base_policy

STATES = [[0.5, -1.0], [0.0, 2.0, 0.25], [-3.0]]
FAIL_MESSAGE = "ValueError: the peer policy was asked to fail"


class PeerPolicy(base_policy.BasePolicy):
    """Deterministic in the observation; fails on a "fail" key."""

    def infer(self, obs):
        if "fail" in obs:
            raise ValueError("the peer policy was asked to fail")
        state = np.asarray(obs["observation/state"]).astype(np.float64)
        actions = (np.arange(3, dtype=np.float64)[:, None] + 1.0) * state[None, :] + 0.5
        out = {"actions": actions, "flag": np.bool_(True), "state_dtype": obs["observation/state"].dtype.str}
        if "prompt" in obs:
            out["prompt"] = obs["prompt"]
        if "observation/image" in obs:
            image = obs["observation/image"]
            out["image_sum"] = int(image.astype(np.int64).sum())
            out["image_shape"] = list(image.shape)
        return out


def healthz(port):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
    try:
        conn.request("GET", "/healthz")
        response = conn.getresponse()
        return response.status, response.read().decode()
    finally:
        conn.close()


def serve(port):
    from openpi_server.websocket_policy_server import WebsocketPolicyServer

    metadata = {"peer": "openpi-server 0.1.0", "reset_pose": np.array([0.0, -1.5, 1.5])}
    server = WebsocketPolicyServer(PeerPolicy(), host="127.0.0.1", port=port, metadata=metadata)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while True:
        if not thread.is_alive():
            sys.exit(f"the openpi server on port {port} stopped before it answered /healthz")
        try:
            if healthz(port)[0] == 200:
                break
        except OSError:
            pass
        if time.monotonic() > deadline:
            sys.exit(f"the openpi server on port {port} did not answer /healthz within 30 s")
        time.sleep(0.05)
    print(f"ready {port}", flush=True)
    thread.join()


def describe(value):
    """A JSON-able account of a decoded value and its Python type."""
    if isinstance(value, np.ndarray):
        return {"type": "ndarray", "dtype": value.dtype.str, "shape": list(value.shape),
                "values": value.astype(np.float64).ravel().tolist()}
    if isinstance(value, np.generic):
        return {"type": "npgeneric", "dtype": value.dtype.str, "value": value.item()}
    if isinstance(value, dict):
        return {"type": "dict", "items": {k: describe(v) for k, v in value.items()}}
    return {"type": type(value).__name__, "value": value}


def client(port):
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    policy = WebsocketClientPolicy(host="127.0.0.1", port=port)
    replies = []
    for i, state in enumerate(STATES):
        obs = {"observation/state": np.array(state, dtype=np.float32), "prompt": f"step {i}"}
        if i == 0:
            obs["observation/image"] = (np.arange(224 * 224 * 3) % 251).astype(np.uint8).reshape(224, 224, 3)
        reply = policy.infer(obs)
        replies.append({"state": state, "reply": describe(reply)})
    try:
        policy.infer({"fail": True})
        error = None
    except RuntimeError as e:
        error = str(e).strip().splitlines()[-1]
    status, body = healthz(port)
    print(json.dumps({
        "metadata": describe(policy.get_server_metadata()),
        "replies": replies,
        "error_last_line": error,
        "healthz": [status, body],
    }), flush=True)


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("serve", "client"):
        sys.exit("usage: openpi_peer.py serve|client PORT")
    {"serve": serve, "client": client}[sys.argv[1]](int(sys.argv[2]))
