#!/usr/bin/env python3
"""Independent check of a LeRobot v3.0 dataset written by plannable, with pyarrow and numpy only.

Usage: read_lerobot.py DATASET_DIR EXPECTATIONS_JSON

The expectations file (written by tests/lerobot_roundtrip.rs) lists the features, tasks and,
per episode, the task, extras and every frame's values as the Rust test generated them. The
layout and types checked here encode LeRobot's own rules (src/lerobot/datasets/utils.py,
feature_utils.py, dataset_metadata.py, io_utils.py, compute_stats.py in huggingface/lerobot)
independently of the Rust code. Exits 1 listing every mismatch, 0 if none.
"""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

DEFAULT_FEATURES = [
    ("timestamp", "float32"),
    ("frame_index", "int64"),
    ("episode_index", "int64"),
    ("index", "int64"),
    ("task_index", "int64"),
]
INFO_KEYS = [
    "codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
    "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path", "features",
]
EPISODE_COLUMNS = [
    "episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
    "dataset_to_index",
]
META_COLUMNS = ["meta/episodes/chunk_index", "meta/episodes/file_index"]
STAT_NAMES = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
ARROW = {"float32": pa.float32(), "float64": pa.float64(), "int64": pa.int64(), "bool": pa.bool_()}
NUMPY = {"float32": np.float32, "float64": np.float64, "int64": np.int64, "bool": np.bool_}
IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
EXTRA_TYPES = {"string": pa.string(), "int64": pa.int64(), "bool": pa.bool_(), "double": pa.float64()}

failures = []


def check(condition, message):
    if not condition:
        failures.append(message)
    return condition


def close(a, b, what):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ok = a.shape == b.shape and np.allclose(a, b, rtol=1e-9, atol=1e-12)
    return check(ok, f"{what}: {a.tolist()} != expected {b.tolist()}")


def arrow_type(feature):
    """The Arrow type datasets uses for a LeRobot feature (get_hf_features_from_features)."""
    if feature["dtype"] == "image":
        return IMAGE_TYPE
    width = int(np.prod(feature["shape"]))
    element = ARROW[feature["dtype"]]
    return element if feature["shape"] == [1] else pa.list_(element, width)


def hf_feature(feature):
    """The serialised datasets feature (Value / Sequence / Image) of a LeRobot feature."""
    if feature["dtype"] == "image":
        return {"_type": "Image"}
    value = {"dtype": feature["dtype"], "_type": "Value"}
    if feature["shape"] == [1]:
        return value
    return {"feature": value, "length": feature["shape"][0], "_type": "Sequence"}


def all_features(expect):
    defaults = [{"name": n, "dtype": d, "shape": [1], "names": None} for n, d in DEFAULT_FEATURES]
    return expect["features"] + defaults


def frame_matrix(expect, episode, feature, first_index, task_index):
    """Every frame's values of `feature` in `episode` as a (frames, width) float64 array."""
    name, n = feature["name"], episode["length"]
    t = np.arange(n)
    defaults = {
        "timestamp": (t / expect["fps"]).astype(np.float32),
        "frame_index": t,
        "episode_index": np.full(n, episode["episode_index"]),
        "index": first_index + t,
        "task_index": np.full(n, task_index),
    }
    if name in defaults:
        return defaults[name].astype(np.float64).reshape(n, 1)
    if feature["dtype"] == "image":
        pixels = np.asarray(episode["columns"][name]["rgb"], dtype=np.float64) / 255.0
        return pixels.reshape(n, -1, 3)
    return np.asarray(episode["columns"][name], dtype=np.float64).reshape(n, -1)


def episode_stats(matrix, is_image):
    """LeRobot's per-episode stats with exact (numpy linear) quantiles."""
    flat = matrix.reshape(-1, 3) if is_image else matrix
    stats = {
        "min": flat.min(axis=0), "max": flat.max(axis=0), "mean": flat.mean(axis=0), "std": flat.std(axis=0),
        "count": np.array([matrix.shape[0]]),
    }
    for key, q in QUANTILES.items():
        stats[key] = np.quantile(flat, q, axis=0)
    return stats


def stat_shape(feature):
    return (3, 1, 1) if feature["dtype"] == "image" else (int(np.prod(feature["shape"])),)


def check_layout(root, expect):
    expected_data = {f"data/chunk-{e // 1000:03d}/file-{e % 1000:03d}.parquet" for e in range(len(expect["episodes"]))}
    found_data = {str(p.relative_to(root)) for p in root.glob("data/*/*.parquet")}
    check(found_data == expected_data, f"data files {sorted(found_data)} != {sorted(expected_data)}")
    found_meta = {str(p.relative_to(root)) for p in root.glob("meta/episodes/*/*.parquet")}
    check(found_meta == {"meta/episodes/chunk-000/file-000.parquet"}, f"episode files {sorted(found_meta)}")
    for name in ["meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/plannable.json"]:
        check((root / name).is_file(), f"{name} is missing")
    leftovers = [str(p) for p in root.rglob("*") if p.name.startswith(".") or p.name.endswith((".partial", ".tmp"))]
    check(not leftovers, f"temporary files left: {leftovers}")


def check_info(root, expect):
    info = json.loads((root / "meta/info.json").read_text())
    n = len(expect["episodes"])
    check(list(info) == INFO_KEYS, f"info.json keys {list(info)} != {INFO_KEYS}")
    wanted = {
        "codebase_version": "v3.0", "robot_type": expect["robot_type"], "total_episodes": n,
        "total_frames": sum(e["length"] for e in expect["episodes"]), "total_tasks": len(expect["tasks"]),
        "chunks_size": 1000, "data_files_size_in_mb": 100, "fps": expect["fps"],
        "splits": {"train": f"0:{n}"}, "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
    }
    for key, value in wanted.items():
        check(info.get(key) == value, f"info.json {key} = {info.get(key)!r}, expected {value!r}")
    check(isinstance(info.get("fps"), int), "info.json fps must be an integer")
    features = all_features(expect)
    check(list(info["features"]) == [f["name"] for f in features], f"feature order {list(info['features'])}")
    for f in features:
        got = info["features"].get(f["name"], {})
        want = {"dtype": f["dtype"], "shape": f["shape"], "names": f["names"]}
        check(got == want, f"info.json feature {f['name']}: {got} != {want}")
    plannable = json.loads((root / "meta/plannable.json").read_text())
    check(plannable == expect["plannable"], f"plannable.json {plannable} != {expect['plannable']}")
    return info


def check_tasks(root, expect):
    table = pq.read_table(root / "meta/tasks.parquet")
    pandas_meta = table.schema.pandas_metadata or {}
    check(pandas_meta.get("index_columns") == ["task"], f"tasks.parquet pandas index {pandas_meta.get('index_columns')}")
    check(table.schema.field("task_index").type == pa.int64(), "tasks.parquet task_index is not int64")
    check(table.schema.field("task").type == pa.string(), "tasks.parquet task is not string")
    rows = sorted(zip(table.column("task_index").to_pylist(), table.column("task").to_pylist()))
    check(rows == list(enumerate(expect["tasks"])), f"tasks {rows} != {expect['tasks']}")


def check_episode_types(schema, expect, extras):
    names = schema.names
    stats_columns = [
        f"stats/{f['name']}/{s}" for f in all_features(expect) for s in STAT_NAMES
    ]
    wanted = EPISODE_COLUMNS + stats_columns + META_COLUMNS + sorted(extras)
    check(names == wanted, f"episodes columns {names} != {wanted}")
    check(b"huggingface" not in (schema.metadata or {}), "episodes parquet should carry no huggingface metadata")
    for name in EPISODE_COLUMNS + META_COLUMNS:
        if name != "tasks":
            check(schema.field(name).type == pa.int64(), f"episodes {name} is {schema.field(name).type}")
    check(schema.field("tasks").type == pa.list_(pa.string()), f"episodes tasks is {schema.field('tasks').type}")
    for f in all_features(expect):
        nested = pa.list_(pa.list_(pa.list_(pa.float64())))
        for s in STAT_NAMES:
            want = pa.list_(pa.int64()) if s == "count" else nested if f["dtype"] == "image" else pa.list_(pa.float64())
            got = schema.field(f"stats/{f['name']}/{s}").type
            check(got == want, f"episodes stats/{f['name']}/{s} is {got}, expected {want}")
    for name, kind in extras.items():
        check(schema.field(name).type == EXTRA_TYPES[kind], f"episodes {name} is {schema.field(name).type}, expected {kind}")


def check_episodes(root, expect):
    table = pa.concat_tables([pq.read_table(p) for p in sorted(root.glob("meta/episodes/*/*.parquet"))])
    extras = {k: v["type"] for e in expect["episodes"] for k, v in e["extras"].items()}
    check_episode_types(table.schema, expect, extras)
    rows = table.to_pylist()
    check(len(rows) == len(expect["episodes"]), f"{len(rows)} episode records, expected {len(expect['episodes'])}")
    first_index, per_episode = 0, []
    for row, episode in zip(rows, expect["episodes"]):
        e = episode["episode_index"]
        task_index = expect["tasks"].index(episode["task"])
        want = {
            "episode_index": e, "tasks": [episode["task"]], "length": episode["length"],
            "data/chunk_index": e // 1000, "data/file_index": e % 1000, "dataset_from_index": first_index,
            "dataset_to_index": first_index + episode["length"], "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
        }
        for key, value in want.items():
            check(row[key] == value, f"episode {e} {key} = {row[key]!r}, expected {value!r}")
        for key in extras:
            value = episode["extras"].get(key, {}).get("value")
            check(row[key] == value, f"episode {e} extra {key} = {row[key]!r}, expected {value!r}")
        stats = {}
        for f in all_features(expect):
            matrix = frame_matrix(expect, episode, f, first_index, task_index)
            stats[f["name"]] = episode_stats(matrix, f["dtype"] == "image")
            for s in STAT_NAMES:
                got = np.asarray(row[f"stats/{f['name']}/{s}"])
                shape = (1,) if s == "count" else stat_shape(f)
                check(got.shape == shape, f"episode {e} stats/{f['name']}/{s} has shape {got.shape}, expected {shape}")
                close(got.reshape(-1), stats[f["name"]][s].reshape(-1), f"episode {e} stats/{f['name']}/{s}")
        per_episode.append(stats)
        first_index += episode["length"]
    return per_episode


def check_data(root, expect, info):
    features = all_features(expect)
    first_index = 0
    for episode in expect["episodes"]:
        e, n = episode["episode_index"], episode["length"]
        path = root / info["data_path"].format(chunk_index=e // 1000, file_index=e % 1000)
        table = pq.read_table(path)
        check(table.schema.names == [f["name"] for f in features], f"{path.name} columns {table.schema.names}")
        hf = json.loads(table.schema.metadata.get(b"huggingface", b"{}"))
        hf_features = hf.get("info", {}).get("features", {})
        check(list(hf_features) == [f["name"] for f in features], f"{path} huggingface feature order {list(hf_features)}")
        check(table.num_rows == n, f"{path} has {table.num_rows} rows, expected {n}")
        task_index = expect["tasks"].index(episode["task"])
        for f in features:
            name = f["name"]
            got_type = table.schema.field(name).type
            check(got_type == arrow_type(f), f"{path.name} column {name} is {got_type}, expected {arrow_type(f)}")
            check(hf_features.get(name) == hf_feature(f), f"{path.name} huggingface {name}: {hf_features.get(name)}")
            column = table.column(name).to_pylist()
            if f["dtype"] == "image":
                digests = [hashlib.sha256(c["bytes"]).hexdigest() for c in column]
                check(digests == episode["columns"][name]["png_sha256"], f"episode {e} {name} PNG bytes differ")
                check(all(c["path"] is None for c in column), f"episode {e} {name} paths should be null")
                continue
            got = np.asarray(column, dtype=NUMPY[f["dtype"]]).reshape(n, -1)
            want = frame_matrix(expect, episode, f, first_index, task_index).astype(NUMPY[f["dtype"]])
            check(np.array_equal(got, want), f"episode {e} column {name} values differ: {got.tolist()} vs {want.tolist()}")
        first_index += n


def check_stats(root, expect, per_episode):
    stats = json.loads((root / "meta/stats.json").read_text())
    names = [f["name"] for f in all_features(expect)]
    check(sorted(stats) == sorted(names), f"stats.json features {sorted(stats)}")
    firsts = np.cumsum([0] + [episode["length"] for episode in expect["episodes"]])
    for f in all_features(expect):
        name, parts = f["name"], [s[f["name"]] for s in per_episode]
        counts = np.array([p["count"][0] for p in parts], dtype=np.float64)
        matrices = [
            frame_matrix(expect, episode, f, first, expect["tasks"].index(episode["task"]))
            for episode, first in zip(expect["episodes"], firsts)
        ]
        union = np.concatenate([m.reshape(-1, 3) if f["dtype"] == "image" else m for m in matrices])
        want = {
            "min": union.min(axis=0), "max": union.max(axis=0), "mean": union.mean(axis=0), "std": union.std(axis=0),
            "count": np.array([counts.sum()]),
        }
        for key in QUANTILES:
            want[key] = sum(p[key] * c for p, c in zip(parts, counts)) / counts.sum()
        got = stats.get(name, {})
        check(sorted(got) == sorted(STAT_NAMES), f"stats.json {name} keys {sorted(got)}")
        for key, value in want.items():
            array = np.asarray(got.get(key, []))
            shape = (1,) if key == "count" else stat_shape(f)
            check(array.shape == shape, f"stats.json {name}/{key} has shape {array.shape}, expected {shape}")
            close(array.reshape(-1), np.asarray(value).reshape(-1), f"stats.json {name}/{key}")


def main():
    root, expect = Path(sys.argv[1]), json.loads(Path(sys.argv[2]).read_text())
    check_layout(root, expect)
    info = check_info(root, expect)
    check_tasks(root, expect)
    per_episode = check_episodes(root, expect)
    check_data(root, expect, info)
    check_stats(root, expect, per_episode)
    if failures:
        print(f"{len(failures)} mismatches in {root}:")
        for failure in failures:
            print(" -", failure)
        sys.exit(1)
    print(f"OK: {root} matches the LeRobot v3.0 layout and the expected values")


if __name__ == "__main__":
    main()
