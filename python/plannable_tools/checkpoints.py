"""Random-weight checkpoints in the official layouts, for tests and the encoder benchmark.

    python -m plannable_tools.checkpoints --encoder vjepa2.1 --out tiny.pt             # tiny sizes
    python -m plannable_tools.checkpoints --encoder vjepa2.1 --out vitl.pt --size large

Each file is shaped like a release, so that `convert_weights` reads it as it
reads the real one: VideoMAEv2 a `.pth` with the state dict under `model` and
a `module.` prefix (plus a classifier head, which the converter drops);
V-JEPA 2.1 a `.pt` with `ema_encoder`, `target_encoder` and `predictor`
entries whose names carry `module.backbone.` (as the released files do);
VideoPrism a Flax `.npz` of `params/...` arrays with the layers stacked
(`x_layers`, the "repeated" checkpoints). The values are seeded random
numbers of a sane scale; nothing here is pretrained.

`hf_videomae_to_official` and `official_to_hf_videomae` rename between
transformers' VideoMAEModel and OpenGVLab/VideoMAEv2's VisionTransformer
(the same network), for the parity fixtures and the reference benchmark.
"""

import argparse
import math
import pathlib

import numpy as np
import torch

#: Sizes: tiny ones for tests, and the released ViT-L's.
SIZES = {
    "videomaev2": {"tiny": dict(width=16, depth=2, mlp=64), "large": dict(width=1024, depth=24, mlp=4096)},
    "vjepa2.1": {"tiny": dict(width=24, depth=2, mlp=96), "large": dict(width=1024, depth=24, mlp=4096)},
    "videoprism": {
        "tiny": dict(width=16, heads=2, spatial=2, temporal=1, mlp=32, frames=8),
        "large": dict(width=1024, heads=16, spatial=24, temporal=4, mlp=4096, frames=8),
    },
}


class Random:
    """Seeded random tensors: weights scaled by 1/sqrt(fan-in), norms near 1, biases near 0."""

    def __init__(self, seed):
        self.gen = torch.Generator().manual_seed(seed)

    def weight(self, *shape, fan_in=None):
        fan_in = fan_in or math.prod(shape[1:])
        return torch.randn(shape, generator=self.gen) / math.sqrt(fan_in)

    def vector(self, n, around=0.0, spread=0.2):
        return around + spread * torch.randn(n, generator=self.gen)


def vit_blocks(rand, width, depth, mlp, qkv_bias):
    """The pre-norm ViT blocks of the VideoMAEv2 and V-JEPA 2.1 code bases (`blocks.N.*`)."""
    state = {}
    for i in range(depth):
        p = f"blocks.{i}."
        for norm in ("norm1", "norm2"):
            state[p + norm + ".weight"] = rand.vector(width, around=1.0)
            state[p + norm + ".bias"] = rand.vector(width)
        state[p + "attn.qkv.weight"] = rand.weight(3 * width, width)
        state.update(qkv_bias(p, width))
        state[p + "attn.proj.weight"] = rand.weight(width, width)
        state[p + "attn.proj.bias"] = rand.vector(width)
        state[p + "mlp.fc1.weight"] = rand.weight(mlp, width)
        state[p + "mlp.fc1.bias"] = rand.vector(mlp)
        state[p + "mlp.fc2.weight"] = rand.weight(width, mlp)
        state[p + "mlp.fc2.bias"] = rand.vector(width)
    return state


def videomaev2_checkpoint(width, depth, mlp, seed=0):
    """A fine-tuned VideoMAEv2 VisionTransformer's checkpoint: {"model": {"module." + name: tensor}}."""
    rand = Random(seed)
    state = {
        "patch_embed.proj.weight": rand.weight(width, 3, 2, 16, 16),
        "patch_embed.proj.bias": rand.vector(width),
        "fc_norm.weight": rand.vector(width, around=1.0),
        "fc_norm.bias": rand.vector(width),
        "head.weight": rand.weight(710, width),
        "head.bias": rand.vector(710),
    }
    state.update(
        vit_blocks(
            rand,
            width,
            depth,
            mlp,
            lambda p, d: {p + "attn.q_bias": rand.vector(d), p + "attn.v_bias": rand.vector(d)},
        )
    )
    return {"model": {"module." + k: v for k, v in state.items()}, "epoch": 1}


def vjepa21_checkpoint(width, depth, mlp, seed=0):
    """A V-JEPA 2.1 training checkpoint: the encoder under `ema_encoder` and `target_encoder` (`module.backbone.` names)."""
    rand = Random(seed)
    state = {
        "patch_embed.proj.weight": rand.weight(width, 3, 2, 16, 16),
        "patch_embed.proj.bias": rand.vector(width),
        "patch_embed_img.proj.weight": rand.weight(width, 3, 1, 16, 16),
        "patch_embed_img.proj.bias": rand.vector(width),
        "img_mod_embed": rand.vector(width).view(1, 1, width),
        "video_mod_embed": rand.vector(width).view(1, 1, width),
    }
    state.update(vit_blocks(rand, width, depth, mlp, lambda p, d: {p + "attn.qkv.bias": rand.vector(3 * d)}))
    for i in range(4):
        state[f"norms_block.{i}.weight"] = rand.vector(width, around=1.0)
        state[f"norms_block.{i}.bias"] = rand.vector(width)
    encoder = {"module.backbone." + k: v for k, v in state.items()}
    predictor = {"module.backbone.predictor_embed.weight": rand.weight(8, width)}
    return {"ema_encoder": encoder, "target_encoder": encoder, "predictor": predictor, "epoch": 1}


def videoprism_npz(width, heads, spatial, temporal, mlp, frames, seed=0):
    """A google-deepmind/videoprism Flax checkpoint's flat arrays (`params/...`, layers stacked)."""
    rand = Random(seed)
    head_dim = width // heads
    arrays = {
        "params/patch_projection/linear/kernel": rand.weight(18 * 18 * 3, width, fan_in=18 * 18 * 3),
        "params/patch_projection/linear/bias": rand.vector(width),
        "params/spatial_pos_emb/emb_var": 0.5 * rand.weight(256, width, fan_in=1),
        "params/temporal_pos_emb/emb_var": 0.5 * rand.weight(frames, width, fan_in=1),
    }
    for name in ("spatial_ln", "temporal_ln"):
        arrays[f"params/{name}/scale"] = rand.vector(width)  # Flax layer norms store scale - 1
        arrays[f"params/{name}/bias"] = rand.vector(width)
    for stack, layers in (("spatial", spatial), ("temporal", temporal)):
        root = f"params/{stack}_encoder/transformers_stack/x_layers/"
        for proj in ("query", "key", "value"):
            arrays[root + f"self_attention/{proj}/w"] = rand.weight(layers, width, heads, head_dim, fan_in=width)
            arrays[root + f"self_attention/{proj}/b"] = 0.2 * rand.weight(layers, heads, head_dim, fan_in=1)
        arrays[root + "self_attention/post/w"] = rand.weight(layers, width, heads, head_dim, fan_in=width)
        arrays[root + "self_attention/post/b"] = 0.2 * rand.weight(layers, width, fan_in=1)
        for norm in ("layer_norm", "ff_layer/layer_norm"):
            arrays[root + f"{norm}/scale"] = 0.2 * rand.weight(layers, width, fan_in=1)
            arrays[root + f"{norm}/bias"] = 0.2 * rand.weight(layers, width, fan_in=1)
        arrays[root + "ff_layer/ffn_layer1/linear/kernel"] = rand.weight(layers, width, mlp, fan_in=width)
        arrays[root + "ff_layer/ffn_layer1/linear/bias"] = 0.2 * rand.weight(layers, mlp, fan_in=1)
        arrays[root + "ff_layer/ffn_layer2/linear/kernel"] = rand.weight(layers, mlp, width, fan_in=mlp)
        arrays[root + "ff_layer/ffn_layer2/linear/bias"] = 0.2 * rand.weight(layers, width, fan_in=1)
    return {k: v.numpy() for k, v in arrays.items()}


def write(encoder, out, size="tiny", seed=0):
    """Writes a random checkpoint of `encoder` at `size` to `out` (.pth, .pt or .npz by encoder)."""
    sizes = SIZES[encoder][size]
    out = pathlib.Path(out)
    if encoder == "videomaev2":
        torch.save(videomaev2_checkpoint(seed=seed, **sizes), out)
    elif encoder == "vjepa2.1":
        torch.save(vjepa21_checkpoint(seed=seed, **sizes), out)
    else:
        with open(out, "wb") as f:
            np.savez(f, **videoprism_npz(seed=seed, **sizes))
    return out


VIDEOMAE_RENAMES = (
    ("attn.proj", "attention.output.dense"),
    ("norm1", "layernorm_before"),
    ("norm2", "layernorm_after"),
    ("mlp.fc1", "intermediate.dense"),
    ("mlp.fc2", "output.dense"),
)


def videomae_layer_names(i):
    """(VideoMAEv2 name, transformers name) of each tensor of layer `i` that keeps its values under both:
    all but the query, key and value weights, which VideoMAEv2 holds stacked in one `attn.qkv.weight`."""
    p, q = f"encoder.layer.{i}.", f"blocks.{i}."
    a = p + "attention.attention."
    yield q + "attn.q_bias", a + "query.bias"
    yield q + "attn.v_bias", a + "value.bias"
    for ours, theirs in VIDEOMAE_RENAMES:
        for kind in ("weight", "bias"):
            yield f"{q}{ours}.{kind}", f"{p}{theirs}.{kind}"


def hf_videomae_to_official(state, layers):
    """transformers' VideoMAEModel tensors (use_mean_pooling=False) under VideoMAEv2's VisionTransformer names."""
    out = {
        "patch_embed.proj.weight": state["embeddings.patch_embeddings.projection.weight"],
        "patch_embed.proj.bias": state["embeddings.patch_embeddings.projection.bias"],
        "norm.weight": state["layernorm.weight"],
        "norm.bias": state["layernorm.bias"],
    }
    for i in range(layers):
        a = f"encoder.layer.{i}.attention.attention."
        out[f"blocks.{i}.attn.qkv.weight"] = torch.cat([state[a + n + ".weight"] for n in ("query", "key", "value")])
        for ours, theirs in videomae_layer_names(i):
            out[ours] = state[theirs]
    return out


def official_to_hf_videomae(state, layers):
    """The inverse of `hf_videomae_to_official`, for a VideoMAEModel with `use_mean_pooling` = (no `norm` tensor)."""
    width = state["patch_embed.proj.weight"].shape[0]
    out = {
        "embeddings.patch_embeddings.projection.weight": state["patch_embed.proj.weight"],
        "embeddings.patch_embeddings.projection.bias": state["patch_embed.proj.bias"],
    }
    if "norm.weight" in state:
        out["layernorm.weight"], out["layernorm.bias"] = state["norm.weight"], state["norm.bias"]
    for i in range(layers):
        a = f"encoder.layer.{i}.attention.attention."
        for n, part in zip(("query", "key", "value"), state[f"blocks.{i}.attn.qkv.weight"].split(width)):
            out[a + n + ".weight"] = part
        for ours, theirs in videomae_layer_names(i):
            out[theirs] = state[ours]
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m plannable_tools.checkpoints", description=__doc__.split("\n")[0])
    parser.add_argument("--encoder", required=True, choices=sorted(SIZES))
    parser.add_argument("--out", required=True, type=pathlib.Path)
    parser.add_argument("--size", default="tiny", choices=("tiny", "large"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(write(args.encoder, args.out, args.size, args.seed))


if __name__ == "__main__":
    main()
