"""The PyTorch side of `plannable bench encoder`.

    python -m plannable_tools.bench_encoder prepare --encoder vjepa2 --out DIR
    python -m plannable_tools.bench_encoder time --encoder vjepa2 --weights DIR --batch 1 --repeats 2 --precision fp32,bf16

`prepare` writes a random-weight folder with the released ViT-L
configuration in the layout plannable's Rust loader reads (transformers'
`save_pretrained` for dinov2, vjepa2 and videoprism; the official layout via
`convert_weights` for videomaev2 and vjepa2.1). Nothing in it is
pretrained; it exists so the benchmark runs without downloads.

`time` loads the same folder into the reference implementation, which is
transformers (`Dinov2Model`, `VJEPA2Model`, `VideoMAEModel` for VideoMAEv2
(the same network), `VideoPrismVisionModel`), and times what plannable's
`encode` does for a batch of 16-frame 256x256 histories: the reference
preprocessing (the transformers processor; for VideoMAEv2 a torch bilinear
resize in place of OpenCV's) and the model, after one warm-up call, in each
`--precision`: `fp32`, and `bf16` as a PyTorch user gets it, the fp32 model
under `torch.autocast(device, dtype=torch.bfloat16)`; the precisions take
turns call by call. It prints one JSON line: per precision, seconds per
call of the whole and of the model alone, or `{"unavailable": reason}` when
there is no reference (V-JEPA 2.1 has no
transformers port; transformers may not be installed: it is not a runtime
requirement of plannable).
"""

import argparse
import importlib.util
import json
import pathlib
import sys
import tempfile
import time

import torch

from plannable_tools import checkpoints, convert_weights

HISTORY_FRAMES = 16

#: The reference side's packages (requirements-bench.txt) and the exit
#: status that says one is missing (the Rust side prints the sentence alone).
REFERENCE_PACKAGES = ("transformers", "torchvision")
MISSING_PACKAGES_EXIT = 3


def missing_packages():
    """The reference packages this interpreter cannot import."""
    return [p for p in REFERENCE_PACKAGES if importlib.util.find_spec(p) is None]


def hf():
    missing = missing_packages()
    if missing:
        print(
            f"the PyTorch reference of `plannable bench encoder` needs {' and '.join(missing)} "
            "in the project virtualenv; `make bench-setup` installs them",
            file=sys.stderr,
        )
        raise SystemExit(MISSING_PACKAGES_EXIT)
    import transformers

    return transformers


def prepare(encoder, out):
    """Writes the random-weight ViT-L folder of `encoder` into `out`."""
    out = pathlib.Path(out)
    torch.manual_seed(0)
    if encoder in ("vjepa2.1", "videomaev2"):
        with tempfile.TemporaryDirectory() as tmp:
            if encoder == "vjepa2.1":
                source = checkpoints.write("vjepa2.1", pathlib.Path(tmp) / "vitl.pt", size="large")
            else:
                t = hf()
                config = videomae_config(t, VIDEOMAEV2_LARGE)
                state = checkpoints.hf_videomae_to_official(t.VideoMAEModel(config).state_dict(), 24)
                source = pathlib.Path(tmp) / "vitl.pth"
                torch.save({"model": state}, source)
            convert_weights.convert(encoder, source, out)
        return
    t = hf()
    if encoder == "dinov2":  # facebook/dinov2-large
        model = t.Dinov2Model(
            t.Dinov2Config(
                hidden_size=1024, num_hidden_layers=24, num_attention_heads=16, patch_size=14, image_size=518
            )
        )
    elif encoder == "vjepa2":  # facebook/vjepa2-vitl-fpc64-256: the default config
        model = t.VJEPA2Model(t.VJEPA2Config())
    elif encoder == "videoprism":  # videoprism_public_v1_large
        model = t.VideoPrismVisionModel(
            t.VideoPrismVisionConfig(
                hidden_size=1024,
                num_attention_heads=16,
                intermediate_size=4096,
                num_frames=8,
                num_spatial_layers=24,
                num_temporal_layers=4,
            )
        )
    else:
        raise SystemExit(f"no random ViT-L for {encoder}")
    model.save_pretrained(out, safe_serialization=True)


#: The VideoMAEv2 ViT-L/16's sizes as convert_weights writes them (here with the final `norm`, no `fc_norm`).
VIDEOMAEV2_LARGE = dict(
    img_size=224, patch_size=16, num_frames=16, tubelet_size=2, embed_dim=1024, depth=24, num_heads=16,
    mlp_hidden_dim=4096, layer_norm_eps=1e-6, use_mean_pooling=False,
)  # fmt: skip


def videomae_config(t, c):
    """transformers' VideoMAEConfig for a VideoMAEv2 folder's config.json `c` (the same network)."""
    return t.VideoMAEConfig(
        image_size=c["img_size"],
        patch_size=c["patch_size"],
        num_frames=c["num_frames"],
        tubelet_size=c["tubelet_size"],
        hidden_size=c["embed_dim"],
        num_hidden_layers=c["depth"],
        num_attention_heads=c["num_heads"],
        intermediate_size=c["mlp_hidden_dim"],
        layer_norm_eps=c["layer_norm_eps"],
        use_mean_pooling=c["use_mean_pooling"],
    )


def reference(encoder, weights):
    """(what, model, preprocess): the reference model and a function from uint8 [B, 16, 256, 256, 3] to its inputs."""
    t = hf()
    weights = pathlib.Path(weights)
    if encoder == "dinov2":
        from transformers.image_utils import PILImageResampling

        model = t.AutoModel.from_pretrained(weights)
        processor = t.BitImageProcessor(
            size={"shortest_edge": 256},
            crop_size={"height": 224, "width": 224},
            resample=PILImageResampling.BICUBIC,
        )
        return model, lambda h: {"pixel_values": processor(images=list(h[:, -1]), return_tensors="pt")["pixel_values"]}
    if encoder == "vjepa2":
        model = t.VJEPA2Model.from_pretrained(weights)
        processor = t.VJEPA2VideoProcessor(crop_size=model.config.crop_size)

        def vjepa2_inputs(h):
            pixels = processor(videos=list(h), return_tensors="pt")["pixel_values_videos"]
            return {"pixel_values_videos": pixels, "skip_predictor": True}

        return model, vjepa2_inputs
    if encoder == "videoprism":
        model = t.VideoPrismVisionModel.from_pretrained(weights)
        size = model.config.image_size
        processor = t.LlavaOnevisionVideoProcessor(
            size={"height": size, "width": size}, do_normalize=False, do_sample_frames=False
        )
        stride = HISTORY_FRAMES // model.config.num_frames
        frames = list(range(HISTORY_FRAMES - 1, -1, -stride))[::-1]
        return model, lambda h: {
            "pixel_values_videos": processor(videos=list(h[:, frames]), return_tensors="pt")["pixel_values_videos"]
        }
    if encoder == "videomaev2":
        from safetensors.torch import load_file

        config = json.loads((weights / "config.json").read_text())
        model = t.VideoMAEModel(videomae_config(t, config))
        state = checkpoints.official_to_hf_videomae(load_file(str(weights / "model.safetensors")), config["depth"])
        model.load_state_dict(state, strict=True)
        from transformers.image_utils import IMAGENET_DEFAULT_MEAN, IMAGENET_DEFAULT_STD

        mean = torch.tensor(IMAGENET_DEFAULT_MEAN).view(1, 3, 1, 1)
        std = torch.tensor(IMAGENET_DEFAULT_STD).view(1, 3, 1, 1)

        def videomae_inputs(h):
            b = h.shape[0]
            x = torch.from_numpy(h).flatten(0, 1).permute(0, 3, 1, 2).float()
            size = config["img_size"]
            x = torch.nn.functional.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
            x = (x.round().clamp(0, 255) / 255.0 - mean) / std
            return {"pixel_values": x.view(b, HISTORY_FRAMES, 3, size, size)}

        return model, videomae_inputs
    raise KeyError(encoder)


def time_reference(encoder, weights, batch, repeats, device, precisions=("fp32",)):
    """Seconds per call of the reference (preprocessing + model, and the model alone), per precision."""
    if encoder == "vjepa2.1":
        return {"unavailable": "V-JEPA 2.1 has no transformers port (its code lives in facebookresearch/vjepa2 only)"}
    if encoder == "pixels":
        return {"unavailable": "pixels is plannable's own weight-free encoder"}
    try:
        t = hf()
    except ImportError:
        return {
            "unavailable": "transformers is not installed in this virtualenv (pip install transformers torchvision)"
        }
    model, preprocess = reference(encoder, weights)
    model = model.eval().to(device)
    import numpy as np

    histories = np.random.default_rng(0).integers(0, 256, (batch, HISTORY_FRAMES, 256, 256, 3), dtype=np.uint8)
    device_type = "cuda" if device.startswith("cuda") else "cpu"
    runs = {p: {"seconds": [], "model_seconds": []} for p in precisions}
    with torch.no_grad():
        for i in range(repeats + 1):
            for precision in precisions:
                start = time.perf_counter()
                inputs = {k: v.to(device) if torch.is_tensor(v) else v for k, v in preprocess(histories).items()}
                ready = time.perf_counter()
                with torch.autocast(device_type, dtype=torch.bfloat16, enabled=precision == "bf16"):
                    model(**inputs)
                if device.startswith("cuda"):
                    torch.cuda.synchronize()
                end = time.perf_counter()
                if i > 0:
                    runs[precision]["seconds"].append(end - start)
                    runs[precision]["model_seconds"].append(end - ready)
    return {
        "reference": f"transformers {t.__version__} {type(model).__name__}"
        f" (attention: {model.config._attn_implementation})",
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "runs": runs,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m plannable_tools.bench_encoder", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("prepare")
    p.add_argument("--encoder", required=True)
    p.add_argument("--out", required=True, type=pathlib.Path)
    t = sub.add_parser("time")
    t.add_argument("--encoder", required=True)
    t.add_argument("--weights", type=pathlib.Path)
    t.add_argument("--batch", type=int, default=1)
    t.add_argument("--repeats", type=int, default=2)
    t.add_argument("--device", default="cpu")
    t.add_argument("--precision", default="fp32", help="comma-separated: fp32 and/or bf16 (autocast)")
    args = parser.parse_args(argv)
    if args.command == "prepare":
        prepare(args.encoder, args.out)
    else:
        precisions = tuple(p for p in args.precision.split(",") if p)
        unknown = [p for p in precisions if p not in ("fp32", "bf16")]
        if unknown or not precisions:
            raise SystemExit(f"--precision takes fp32 and/or bf16, got {args.precision!r}")
        timing = time_reference(args.encoder, args.weights, args.batch, args.repeats, args.device, precisions)
        print(json.dumps(timing))
    return 0


if __name__ == "__main__":
    sys.exit(main())
