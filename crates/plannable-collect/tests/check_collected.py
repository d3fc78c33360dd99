#!/usr/bin/env python3
"""Independent check of a dataset written by `plannable collect`.

Usage: check_collected.py DATASET_DIR

Reads the LeRobot v3 files with pyarrow (not plannable's reader), then replays
every episode in Meta-World from its recorded seed and actions and checks each
column against what the simulator does: the 39-d observation bit for bit, the
7-d state as its float32 prefix, reward, success, the done flag, and every
image pixel for pixel against a fresh render with the recorded settings.
Exits 1 listing the mismatches, 0 if there are none.
"""

import io
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from PIL import Image

from plannable_metaworld.env import RenderSettings, TaskEnv

FPS = 80
failures = []


def check(ok, message):
    if not ok:
        failures.append(message)
    return ok


def column(table, name):
    return np.array(table.column(name).to_pylist())


def check_episode(root, record, render):
    ep = record["episode_index"]
    what = f"episode {ep} ({record['plannable/task']} {record['plannable/mode']} #{record['plannable/episode']})"
    data = root / f"data/chunk-{record['data/chunk_index']:03d}/file-{record['data/file_index']:03d}.parquet"
    table = pq.read_table(data)
    rows = table.num_rows
    check(rows == record["length"], f"{what}: {rows} rows, metadata says {record['length']}")
    n = rows - 1
    check(record["plannable/env_steps"] == n, f"{what}: env_steps {record['plannable/env_steps']} != {n}")
    env_state = column(table, "observation.environment_state")
    state = column(table, "observation.state").astype(np.float32)
    action = column(table, "action").astype(np.float32)
    reward = column(table, "next.reward").astype(np.float32)
    success = column(table, "next.success")
    done = column(table, "next.done")
    frame_index = column(table, "frame_index")
    check((frame_index == np.arange(rows)).all(), f"{what}: frame_index is not 0..{rows}")
    check(np.allclose(column(table, "timestamp"), np.arange(rows) / FPS), f"{what}: timestamps")
    check((column(table, "episode_index") == ep).all(), f"{what}: episode_index column")
    index = column(table, "index")
    check(
        (index == np.arange(record["dataset_from_index"], record["dataset_to_index"])).all(),
        f"{what}: global index",
    )
    check((state == env_state[:, :7].astype(np.float32)).all(), f"{what}: state is not obs[0:7]")
    check(done.tolist() == [False] * n + [True], f"{what}: next.done must be true only at the final frame")
    check((action[n] == 0).all() and reward[n] == 0, f"{what}: final frame must hold a zero action and reward")
    images = table.column("observation.images.corner").to_pylist()

    env = TaskEnv(record["plannable/task"], render)
    try:
        obs = env.reset(record["plannable/seed"])
        check(obs.tobytes() == env_state[0].tobytes(), f"{what}: reset observation differs")
        frames = [env.render()]
        for i in range(n):
            o, r, s, _, _ = env.step(action[i : i + 1], "none")
            check(o[0].tobytes() == env_state[i + 1].tobytes(), f"{what}: observation {i + 1} differs")
            check(np.float32(r[0]) == reward[i], f"{what}: reward {i} {reward[i]} != {r[0]}")
            check(bool(s[0]) == bool(success[i]), f"{what}: success {i}")
            frames.append(env.render())
    finally:
        env.close()
    for i, (img, frame) in enumerate(zip(images, frames)):
        decoded = np.asarray(Image.open(io.BytesIO(img["bytes"])).convert("RGB"))
        if not check(decoded.shape == frame.shape and (decoded == frame).all(), f"{what}: image {i} differs from a fresh render"):
            break
    solved = bool(success[:n].any())
    check(record["plannable/success"] == solved, f"{what}: plannable/success")
    if record["plannable/mode"] == "expert":
        check(record["plannable/expert_success"] == solved, f"{what}: plannable/expert_success")
    return rows


def main():
    root = Path(sys.argv[1])
    info = json.loads((root / "meta/info.json").read_text())
    settings = json.loads((root / "meta/plannable.json").read_text())
    r = settings["render"]
    render = RenderSettings(r["width"], r["height"], r["camera"], r["fast"])
    records = []
    for path in sorted((root / "meta/episodes").glob("chunk-*/file-*.parquet")):
        records += pq.read_table(path).to_pylist()
    check(len(records) == info["total_episodes"], f"{len(records)} records, info.json says {info['total_episodes']}")
    frames = sum(check_episode(root, rec, render) for rec in records)
    check(frames == info["total_frames"], f"{frames} frames, info.json says {info['total_frames']}")
    keys = [(r["plannable/task"], r["plannable/mode"], r["plannable/episode"]) for r in records]
    check(len(keys) == len(set(keys)), f"duplicate episodes: {keys}")
    for f in failures:
        print("MISMATCH:", f)
    print(f"checked {len(records)} episodes, {frames} frames: {len(failures)} mismatches")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
