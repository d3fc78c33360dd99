"""Converts official encoder checkpoints into the folders plannable's Rust encoders load.

    python -m plannable_tools.convert_weights --encoder vjepa2.1 \
        --input vjepa2_1_vitl_dist_vitG_384.pt --out models/vjepa2.1-vitl
    (`plannable convert-weights` runs exactly this with the project virtualenv's python)

Writes OUT/model.safetensors (and, for `vjepa2-ac`, OUT/predictor.safetensors)
and OUT/config.json (every size the Rust loader needs, the tensors read from
the checkpoint and where they came from):

- `videomaev2`: an OpenGVLab/VideoMAEv2 `.pth`/`.pt` (a fine-tuned or
  distilled `VisionTransformer` of `models/modeling_finetune.py`, or the
  encoder of a pre-training checkpoint) or a `.safetensors` file. The state
  dict is taken from `model` or `module` (as `run_class_finetuning.py
  --model_key model|module`), the prefixes `_orig_mod.`, `module.`,
  `backbone.`, `model.` and a pre-training checkpoint's `encoder.` are
  stripped, and the encoder's tensors are written under their official names
  (`patch_embed.proj`, `blocks.N.attn.qkv` with `q_bias`/`v_bias`, `norm1`,
  `norm2`, `mlp.fc1`/`fc2`, `fc_norm` or `norm`); the classifier head and a
  pre-training decoder are left out.
- `vjepa2.1`: a facebookresearch/vjepa2 V-JEPA 2.1 `.pt`: the encoder
  under `ema_encoder` (else `target_encoder`, or `--key`), with `module.` and
  `backbone.` removed as `src/hub/backbones.py::_clean_backbone_key` does;
  every tensor is kept under its official name.
- `vjepa2-ac`: facebookresearch/vjepa2's V-JEPA 2-AC `.pt`
  (`vjepa2-ac-vitg.pt`, the hub's `vjepa2_ac_vit_giant`): a dict with an
  `encoder` and a `predictor` state dict. `module.` and `backbone.` are
  removed from the names as `src/hub/backbones.py::_clean_backbone_key`
  does; OUT/model.safetensors holds the encoder (the ViT-g/16 of
  `src/models/vision_transformer.py`: `patch_embed.proj`, `blocks.N.*`,
  `norm`) and OUT/predictor.safetensors the action-conditioned predictor
  (`src/models/ac_predictor.py`: `predictor_embed`, `action_encoder`,
  `state_encoder`, `extrinsics_encoder` (unused, kept), `predictor_blocks.N.*`,
  `predictor_norm`, `predictor_proj`), each under its official name. The
  predictor's sizes go under `predictor` in config.json. Its heads are
  `width / 64` (the release: 1024 / 16; the reference's RoPE splits a head
  of 64 into 20/20/20 + 4), and its frame limit is the hub's
  `num_frames / tubelet = 64 / 2 = 32` (the attention mask is not stored).
- `videoprism`: a google-deepmind/videoprism Flax `.npz`
  (`flax_large_f8r288_repeated.npz` = `videoprism_public_v1_large`, or the
  vision encoder of an LVT checkpoint): the backbone's parameters mapped to
  the layout of transformers' `VideoPrismVisionModel` exactly as
  transformers' `convert_videoprism_weights_to_hf.py` maps them (per-layer
  tensors unstacked, Flax kernels transposed, the patch projection reshaped
  into a Conv3d kernel), with a config.json that transformers also loads.

Sizes are read from the tensors. Two things are not stored in the weights:
the number of attention heads of the VideoMAEv2 and V-JEPA 2.1 / 2-AC
encoders (taken from the width of the released models: 384 -> 6, 768 -> 12,
1024 -> 16, 1280 -> 16, 1408 -> 16 (VideoMAEv2) or 22 (V-JEPA), 1664 -> 26;
else give --num-heads) and the input size (224 for VideoMAEv2, 384 for V-JEPA
2.1, 256 for V-JEPA 2-AC; the encoders' released sizes; --image-size changes
it).

Checkpoints are read with `torch.load(weights_only=True)`, which refuses
anything but tensors and plain containers; `--allow-pickle` lifts that for a
file you trust. Exit status 2 with a one-line reason when the input is not
what the encoder needs.
"""

import argparse
import hashlib
import json
import math
import pathlib
import pickle
import re
import sys

import numpy as np
import torch
from safetensors.torch import save_file

#: The attention heads of the released models, by width.
VIDEOMAEV2_HEADS = {384: 6, 768: 12, 1024: 16, 1280: 16, 1408: 16}
VJEPA21_HEADS = {384: 6, 768: 12, 1024: 16, 1280: 16, 1408: 22, 1664: 26}


class ConversionError(Exception):
    """The input is not a checkpoint of the encoder asked for (the message says why)."""


def load_torch(path, allow_pickle):
    """The object stored in a .pt/.pth (tensors only unless allow_pickle) or the tensors of a .safetensors file."""
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    first_line = lambda err: str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__  # noqa: E731
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "Weights only load failed" not in str(err):
            raise ConversionError(f"{path} is not a PyTorch checkpoint ({first_line(err)})") from None
        if not allow_pickle:
            raise ConversionError(
                f"{path} holds Python objects besides tensors, which torch.load(weights_only=True) refuses; "
                "rerun with --allow-pickle only if you trust the file"
            ) from None
        return torch.load(path, map_location="cpu", weights_only=False)
    except (RuntimeError, EOFError, OSError, ValueError) as err:
        raise ConversionError(f"{path} is not a PyTorch checkpoint ({first_line(err)})") from None


def tensors_of(obj, path):
    """The tensor entries of a state dict, refusing anything that is not one."""
    if not isinstance(obj, dict) or not obj:
        raise ConversionError(f"{path} does not hold a state dict (a mapping of names to tensors)")
    return {k: v for k, v in obj.items() if isinstance(v, torch.Tensor)}


def count_blocks(state, prefix="blocks."):
    ids = {int(m.group(1)) for k in state for m in [re.match(re.escape(prefix) + r"(\d+)\.", k)] if m}
    if not ids or ids != set(range(len(ids))):
        raise ConversionError(f"no consecutive `{prefix}N.` tensors found")
    return len(ids)


def heads_for(width, table, given, encoder):
    if given:
        if width % given:
            raise ConversionError(f"--num-heads {given} does not divide the width {width}")
        return given
    if width not in table:
        raise ConversionError(
            f"a {encoder} of width {width} is not a released size ({', '.join(map(str, table))}); give --num-heads"
        )
    return table[width]


def require(state, name, what):
    if name not in state:
        raise ConversionError(f"no tensor `{name}`: {what}")
    return state[name]


def refuse_if(state, name, what):
    if name in state:
        raise ConversionError(f"tensor `{name}` found: {what} is not supported")


def convert_videomaev2(path, args):
    ckpt = load_torch(path, args.allow_pickle)
    source = "file"
    for key in ("model", "module"):
        if isinstance(ckpt, dict) and isinstance(ckpt.get(key), dict):
            ckpt, source = ckpt[key], key
            break
    state = tensors_of(ckpt, path)
    for prefix in ("_orig_mod.", "module.", "backbone.", "model."):
        if all(k.startswith(prefix) for k in state):
            state = {k[len(prefix) :]: v for k, v in state.items()}
    if "patch_embed.proj.weight" not in state and any(k.startswith("encoder.") for k in state):
        state = {k[len("encoder.") :]: v for k, v in state.items() if k.startswith("encoder.")}
    proj = require(state, "patch_embed.proj.weight", "not a VideoMAEv2 ViT checkpoint")
    refuse_if(state, "blocks.0.gamma_1", "layer scale (init_values > 0)")
    refuse_if(state, "blocks.0.attn.scale", "cosine attention (cos_attn)")
    refuse_if(state, "pos_embed", "a learnable position embedding (use_learnable_pos_emb)")
    if proj.ndim != 5:
        raise ConversionError(f"`patch_embed.proj.weight` has shape {list(proj.shape)}, expected a Conv3d kernel")
    width, channels, tubelet, patch, _ = proj.shape
    depth = count_blocks(state)
    mean_pooling = "fc_norm.weight" in state
    if not mean_pooling and "norm.weight" not in state:
        raise ConversionError("neither `fc_norm.weight` nor `norm.weight` found: the checkpoint has no final norm")
    keep = ("patch_embed.", "blocks.", "fc_norm." if mean_pooling else "norm.")
    tensors = {k: v for k, v in state.items() if k.startswith(keep)}
    config = {
        "model_type": "videomaev2",
        "img_size": args.image_size or 224,
        "patch_size": patch,
        "num_frames": 16,
        "tubelet_size": tubelet,
        "in_chans": channels,
        "embed_dim": width,
        "depth": depth,
        "num_heads": heads_for(width, VIDEOMAEV2_HEADS, args.num_heads, "VideoMAEv2"),
        "mlp_hidden_dim": require(state, "blocks.0.mlp.fc1.weight", "no MLP").shape[0],
        "qkv_bias": "blocks.0.attn.q_bias" in state,
        "layer_norm_eps": 1e-6,
        "use_mean_pooling": mean_pooling,
    }
    return tensors, config, source, sorted(set(state) - set(tensors))


def convert_vjepa21(path, args):
    ckpt = load_torch(path, args.allow_pickle)
    keys = [args.key] if args.key else ["ema_encoder", "target_encoder"]
    found = [k for k in keys if isinstance(ckpt, dict) and isinstance(ckpt.get(k), dict)]
    if not found:
        have = ", ".join(sorted(ckpt)) if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ConversionError(f"{path} has no {' or '.join(keys)} state dict (it holds: {have})")
    source = found[0]
    state = {k.replace("module.", "").replace("backbone.", ""): v for k, v in tensors_of(ckpt[source], path).items()}
    proj = require(state, "patch_embed.proj.weight", "not a V-JEPA encoder")
    refuse_if(state, "pos_embed", "an absolute position embedding (a V-JEPA 1 encoder without RoPE)")
    refuse_if(state, "blocks.0.mlp.fc3.weight", "the SwiGLU MLP (use_silu)")
    if proj.ndim != 5:
        raise ConversionError(f"`patch_embed.proj.weight` has shape {list(proj.shape)}, expected a Conv3d kernel")
    width, channels, tubelet, patch, _ = proj.shape
    norms = count_blocks(state, "norms_block.")
    config = {
        "model_type": "vjepa2_1",
        "img_size": args.image_size or 384,
        "patch_size": patch,
        "tubelet_size": tubelet,
        "in_chans": channels,
        "embed_dim": width,
        "depth": count_blocks(state),
        "num_heads": heads_for(width, VJEPA21_HEADS, args.num_heads, "V-JEPA 2.1"),
        "mlp_hidden_dim": require(state, "blocks.0.mlp.fc1.weight", "no MLP").shape[0],
        "qkv_bias": "blocks.0.attn.qkv.bias" in state,
        "layer_norm_eps": 1e-6,
        "interpolate_rope": True,
        "modality_embedding": "video_mod_embed" in state,
        "img_temporal_dim_size": 1 if "patch_embed_img.proj.weight" in state else None,
        "num_output_norms": norms,
    }
    return state, config, source, []


def convert_videoprism(path, args):
    if path.suffix != ".npz":
        raise ConversionError(f"{path}: VideoPrism weights are the Flax .npz of google-deepmind/videoprism")
    flat = dict(np.load(path, allow_pickle=False))
    base = "params/vision_encoder/" if "params/vision_encoder/patch_projection/linear/kernel" in flat else "params/"
    source = base.rstrip("/")
    used = set()

    def get(name):
        if base + name not in flat:
            raise ConversionError(f"no array `{base + name}`: not a VideoPrism checkpoint")
        used.add(base + name)
        return torch.from_numpy(np.ascontiguousarray(flat[base + name]))

    kernel = get("patch_projection/linear/kernel")  # [P * P * C, D], rows in (p, q, c) order
    width = kernel.shape[1]
    patch = math.isqrt(kernel.shape[0] // 3)
    spatial = get("spatial_pos_emb/emb_var")  # [S, D]
    grid = math.isqrt(spatial.shape[0])
    frames = get("temporal_pos_emb/emb_var").shape[0]
    tensors = {
        "spatial_embeddings.patch_embeddings.projection.weight": kernel.T.reshape(width, 1, patch, patch, 3)
        .permute(0, 4, 1, 2, 3)
        .contiguous(),
        "spatial_embeddings.patch_embeddings.projection.bias": get("patch_projection/linear/bias"),
        "spatial_embeddings.position_embeddings": spatial[None],
        "temporal_embeddings.position_embeddings": get("temporal_pos_emb/emb_var")[None],
        "layernorm1.weight": get("spatial_ln/scale"),
        "layernorm1.bias": get("spatial_ln/bias"),
        "layernorm2.weight": get("temporal_ln/scale"),
        "layernorm2.bias": get("temporal_ln/bias"),
    }
    layers = {}
    for stack in ("spatial", "temporal"):
        root = f"{stack}_encoder/transformers_stack/x_layers/"
        query = get(root + "self_attention/query/w")  # [L, D, N, H]
        count, _, heads, head_dim = query.shape
        layers[stack] = count
        for layer in range(count):
            out = f"{stack}_layers.{layer}."
            for flax_name, hf_name in (("query", "q_proj"), ("key", "k_proj"), ("value", "v_proj")):
                w = get(root + f"self_attention/{flax_name}/w")[layer]
                tensors[out + f"attention.{hf_name}.weight"] = w.reshape(width, -1).T.contiguous()
                tensors[out + f"attention.{hf_name}.bias"] = get(root + f"self_attention/{flax_name}/b")[layer].reshape(
                    -1
                )
            tensors[out + "attention.o_proj.weight"] = get(root + "self_attention/post/w")[layer].reshape(width, -1)
            tensors[out + "attention.o_proj.bias"] = get(root + "self_attention/post/b")[layer]
            for flax_ln, hf_ln in (("layer_norm", "layernorm_before"), ("ff_layer/layer_norm", "layernorm_after")):
                tensors[out + f"{hf_ln}.weight"] = get(root + f"{flax_ln}/scale")[layer]
                tensors[out + f"{hf_ln}.bias"] = get(root + f"{flax_ln}/bias")[layer]
            for i in (1, 2):
                ffn = root + f"ff_layer/ffn_layer{i}/linear/"
                tensors[out + f"mlp.fc{i}.weight"] = get(ffn + "kernel")[layer].T.contiguous()
                tensors[out + f"mlp.fc{i}.bias"] = get(ffn + "bias")[layer]
    config = {
        "model_type": "videoprism_vision_model",
        "image_size": grid * patch,
        "num_frames": frames,
        "tubelet_size": [1, patch, patch],
        "num_channels": 3,
        "hidden_size": width,
        "num_attention_heads": heads,
        "intermediate_size": get("spatial_encoder/transformers_stack/x_layers/ff_layer/ffn_layer1/linear/kernel").shape[
            -1
        ],
        "hidden_act": "gelu_python",
        "layer_norm_eps": 1e-6,
        "qkv_bias": True,
        "num_spatial_layers": layers["spatial"],
        "num_temporal_layers": layers["temporal"],
        "attn_logit_softcapping": 50.0,
    }
    if heads * head_dim != width:
        raise ConversionError(f"{heads} heads of {head_dim} do not make the width {width}")
    return tensors, config, source, sorted(set(flat) - used)


def clean_backbone_keys(state):
    """`src/hub/backbones.py::_clean_backbone_key`: `module.` and `backbone.` removed wherever they occur."""
    return {k.replace("module.", "").replace("backbone.", ""): v for k, v in state.items()}


#: The hub's `_make_vjepa2_ac_model(num_frames=64, tubelet_size=2)`: the attention mask covers 32 frames.
VJEPA2_AC_MAX_FRAMES = 64 // 2
#: The predictor's head width: the release's 1024 / 16.
VJEPA2_AC_HEAD_DIM = 64


def convert_vjepa2_ac(path, args):
    ckpt = load_torch(path, args.allow_pickle)
    if not isinstance(ckpt, dict) or not all(isinstance(ckpt.get(k), dict) for k in ("encoder", "predictor")):
        have = ", ".join(sorted(map(str, ckpt))) if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ConversionError(f"{path} has no `encoder` and `predictor` state dicts (it holds: {have})")
    encoder = clean_backbone_keys(tensors_of(ckpt["encoder"], path))
    predictor = clean_backbone_keys(tensors_of(ckpt["predictor"], path))
    proj = require(encoder, "patch_embed.proj.weight", "not a V-JEPA 2 encoder")
    refuse_if(encoder, "blocks.0.mlp.fc3.weight", "the SwiGLU MLP (use_silu)")
    if proj.ndim != 5:
        raise ConversionError(f"`patch_embed.proj.weight` has shape {list(proj.shape)}, expected a Conv3d kernel")
    width, channels, tubelet, patch, _ = proj.shape
    require(encoder, "norm.weight", "the encoder has no final `norm`")
    embed = require(predictor, "predictor_embed.weight", "not a V-JEPA 2-AC predictor")
    refuse_if(predictor, "predictor_blocks.0.mlp.fc3.weight", "the SwiGLU predictor MLP (use_silu)")
    pred_width, latent = embed.shape
    if latent != width:
        raise ConversionError(f"the predictor takes {latent}-d latents but the encoder makes {width}-d ones")
    if pred_width % VJEPA2_AC_HEAD_DIM:
        raise ConversionError(f"a predictor width of {pred_width} is not a whole number of 64-wide heads")
    action = require(predictor, "action_encoder.weight", "no action encoder")
    state = require(predictor, "state_encoder.weight", "no state encoder")
    img_size = args.image_size or 256
    config = {
        "model_type": "vjepa2_ac",
        "img_size": img_size,
        "patch_size": patch,
        "tubelet_size": tubelet,
        "in_chans": channels,
        "embed_dim": width,
        "depth": count_blocks(encoder),
        "num_heads": heads_for(width, VJEPA21_HEADS, args.num_heads, "V-JEPA 2-AC encoder"),
        "mlp_hidden_dim": require(encoder, "blocks.0.mlp.fc1.weight", "no MLP").shape[0],
        "qkv_bias": "blocks.0.attn.qkv.bias" in encoder,
        "layer_norm_eps": 1e-6,
        "normalize_reps_eps": 1e-5,
        "predictor": {
            "embed_dim": width,
            "predictor_embed_dim": pred_width,
            "depth": count_blocks(predictor, "predictor_blocks."),
            "num_heads": pred_width // VJEPA2_AC_HEAD_DIM,
            "mlp_hidden_dim": require(predictor, "predictor_blocks.0.mlp.fc1.weight", "no MLP").shape[0],
            "qkv_bias": "predictor_blocks.0.attn.qkv.bias" in predictor,
            "layer_norm_eps": 1e-6,
            "action_dim": action.shape[1],
            "state_dim": state.shape[1],
            "grid_height": img_size // patch,
            "grid_width": img_size // patch,
            "max_frames": VJEPA2_AC_MAX_FRAMES,
            "use_extrinsics": False,
        },
    }
    return {"model.safetensors": encoder, "predictor.safetensors": predictor}, config, "encoder, predictor", []


ENCODERS = {
    "videomaev2": convert_videomaev2,
    "vjepa2.1": convert_vjepa21,
    "vjepa2-ac": convert_vjepa2_ac,
    "videoprism": convert_videoprism,
}


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 24), b""):
            h.update(chunk)
    return h.hexdigest()


def convert(encoder, input_path, out_dir, num_heads=None, image_size=None, key=None, allow_pickle=False):
    """Converts `input_path` for `encoder` into `out_dir`; returns the config written."""
    input_path, out_dir = pathlib.Path(input_path), pathlib.Path(out_dir)
    if encoder not in ENCODERS:
        raise ConversionError(f"--encoder {encoder} is not convertible (convertible: {', '.join(ENCODERS)})")
    if not input_path.is_file():
        raise ConversionError(f"{input_path} is not a file")
    args = argparse.Namespace(num_heads=num_heads, image_size=image_size, key=key, allow_pickle=allow_pickle)
    tensors, config, source, dropped = ENCODERS[encoder](input_path, args)
    config["converted_from"] = {
        "file": input_path.name,
        "sha256": sha256(input_path),
        "entry": source,
        "dropped": dropped,
    }
    files = tensors if all(isinstance(v, dict) for v in tensors.values()) else {"model.safetensors": tensors}
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, part in files.items():
        save_file({k: v.contiguous() for k, v in part.items()}, str(out_dir / name))
    (out_dir / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    return config


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m plannable_tools.convert_weights", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--encoder", required=True, choices=sorted(ENCODERS))
    parser.add_argument("--input", required=True, type=pathlib.Path, help="the official checkpoint")
    parser.add_argument("--out", required=True, type=pathlib.Path, help="the folder to write")
    parser.add_argument("--num-heads", type=int, help="attention heads, for a width that is not a released size")
    parser.add_argument("--image-size", type=int, help="input size in pixels (default: the released size)")
    parser.add_argument("--key", help="V-JEPA 2.1: the checkpoint entry holding the encoder")
    parser.add_argument(
        "--allow-pickle", action="store_true", help="unpickle a trusted .pt that holds more than tensors"
    )
    args = parser.parse_args(argv)
    try:
        config = convert(
            args.encoder, args.input, args.out, args.num_heads, args.image_size, args.key, args.allow_pickle
        )
    except ConversionError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    entry = config["converted_from"]
    print(
        f"converted {entry['file']} ({entry['entry']}) into {args.out}: "
        f"{json.dumps({k: v for k, v in config.items() if k != 'converted_from'})}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
