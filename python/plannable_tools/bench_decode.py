"""The reference side of `plannable bench decode`: PyAV decoding the video spans of every episode
and video camera of a LeRobot dataset (v2.x: one file per episode from 0; v3.0: the episode's
`from_timestamp`..`to_timestamp` in its file) the way LeRobot's pyav path does: seek back to the
keyframe before the span, decode to rgb24 until past its end.

    python -m plannable_tools.bench_decode time --dataset DIR --repeats 5

Prints one JSON line `{"frames", "spans", "seconds"}` of the timed passes (after one untimed).
Exit status 3 with one sentence when PyAV (`av`, installed by `make bench-setup`) is missing.
"""

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

#: The exit status that says a reference package is missing (as bench_encoder's).
MISSING_PACKAGES_EXIT = 3


def spans(root):
    """(path, start, end) of every episode and video camera of the dataset in `root`."""
    import pyarrow.parquet as pq

    info = json.loads((root / "meta/info.json").read_text())
    cameras = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    chunks = info.get("chunks_size", 1000)
    out = []
    if info["codebase_version"].startswith("v2"):
        with open(root / "meta/episodes.jsonl") as f:
            episodes = [json.loads(line) for line in f if line.strip()]
        for ep in episodes:
            e = ep["episode_index"]
            for cam in cameras:
                path = root / info["video_path"].format(episode_chunk=e // chunks, video_key=cam, episode_index=e)
                out.append((path, 0.0, ep["length"] / info["fps"]))
        return out
    episodes = []
    for file in sorted((root / "meta/episodes").rglob("*.parquet")):
        episodes.extend(pq.read_table(file).to_pylist())
    for ep in episodes:
        for cam in cameras:
            path = root / info["video_path"].format(
                video_key=cam, chunk_index=ep[f"videos/{cam}/chunk_index"], file_index=ep[f"videos/{cam}/file_index"]
            )
            out.append((path, ep[f"videos/{cam}/from_timestamp"], ep[f"videos/{cam}/to_timestamp"]))
    return out


def decode_span(av, path, start, end):
    """Frames of [start, end) decoded to RGB."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        container.seek(int(start / stream.time_base), stream=stream, backward=True, any_frame=False)
        n = 0
        for frame in container.decode(stream):
            t = float(frame.pts * stream.time_base)
            if t < start - 1e-4:
                continue
            if t >= end - 1e-4:
                break
            frame.to_ndarray(format="rgb24")
            n += 1
        return n


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("step", choices=["time"])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    if importlib.util.find_spec("av") is None:
        print(
            "the PyAV reference of `plannable bench decode` needs av in the project virtualenv; "
            "`make bench-setup` installs it",
            file=sys.stderr,
        )
        raise SystemExit(MISSING_PACKAGES_EXIT)
    import av

    todo = spans(args.dataset)
    for path, a, b in todo:
        decode_span(av, path, a, b)
    start = time.perf_counter()
    frames = sum(decode_span(av, p, a, b) for _ in range(args.repeats) for p, a, b in todo)
    seconds = time.perf_counter() - start
    print(json.dumps({"frames": frames, "spans": args.repeats * len(todo), "seconds": seconds}))


if __name__ == "__main__":
    main()
