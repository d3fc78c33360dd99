"""Regenerates the parity fixtures of plannable-encoders (tests/fixtures/).

The Rust encoders are checked against the reference implementation, Hugging
Face transformers, on tiny random-weight models: the model classes are the
real ones (Dinov2Model, Dinov2WithRegistersModel, VJEPA2Model,
VideoPrismVisionModel, VideoMAEModel), only the sizes in config.json are small,
and the folders are written by `save_pretrained`, so config.json and
model.safetensors have the key names of the real checkpoints
(facebook/dinov2-large, facebook/dinov2-with-registers-large,
facebook/vjepa2-vitl-fpc64-256, google/videoprism-large-f8r288 as converted by
transformers). The Rust tests load these folders through the same loader as
the real weights.

VideoMAEv2 has no transformers class, but transformers' VideoMAEModel is the
same network (pre-norm blocks, query and value biases without a key bias, the
fixed sine-cosine table): its tiny random model is renamed into the official
OpenGVLab/VideoMAEv2 layout (`plannable_tools.checkpoints.hf_videomae_to_official`),
saved as a `.pth` shaped like a released file, and converted by plannable's own converter
(python/plannable_tools/convert_weights.py), so the fixture is what
`plannable convert-weights` makes of a release.

What it writes:

  fixtures/dinov2/                config.json, model.safetensors, reference.safetensors
  fixtures/dinov2_with_registers/ the same
  fixtures/vjepa2/                the same
  fixtures/videomaev2/            config.json and model.safetensors from convert-weights, reference.safetensors
  fixtures/videoprism/            config.json, model.safetensors, reference.safetensors
  fixtures/preprocess.safetensors the reference image/video processors' outputs

Each reference.safetensors holds
  `encode`         the encoder's tokens for `synthetic_histories(2)` (the full
                   path: reference processor, then the model; DINOv2 [B,1,16,16,D]
                   from the last frame, V-JEPA 2 [B,8,16,16,D] from all 16 frames
                   with B = 1 to keep the file small; the video encoders
                   below also B = 1): VideoMAEv2 [1,8,14,14,D] from all 16 frames prepared by
                   its official transform (OpenCV resize), after the final
                   norm, and `encode_unnormed`, the same tokens before it
                   (what a mean-pooling checkpoint outputs); VideoPrism
                   [1,8,16,16,D] from history frames 1, 3, ..., 15 through
                   transformers' VideoPrism processor (its tiny model caps
                   attention logits at 2, not 50, so that the cap bends them);
  `pixels_in`/`pixels_out`  a model-level check on a differently sized input
                   (`last_hidden_state` for given pixel values; not for
                   VideoMAEv2, which takes one size only); V-JEPA 2 also
                   `single_in`/`single_out`, a one-frame clip.

The observation histories are not stored: `synthetic_histories` is a 32-bit
integer hash that tests/parity.rs computes identically.

To regenerate (needs network access to PyPI only, never to a model hub):

    cd /work/main   # the workspace root
    .venv/bin/pip install transformers torchvision==0.28.0 opencv-python-headless   # torchvision 0.28 pairs with torch 2.13
    .venv/bin/python crates/plannable-encoders/tests/make_fixtures.py

transformers and OpenCV are needed only here, never by the tests. The
fixtures were made with transformers 5.27.1, torchvision 0.28.0,
opencv-python-headless 5.1.0.95 and torch 2.13.0 on an AVX512 CPU
(OpenCV's resize is bit-exact only with its SIMD kernels, which x86-64 builds use).
"""

import json
import math
import pathlib
import sys
import tempfile

import cv2
import numpy as np
import torch
from safetensors.torch import save_file
from transformers import (
    BitImageProcessor,
    Dinov2Config,
    Dinov2Model,
    Dinov2WithRegistersConfig,
    Dinov2WithRegistersModel,
    LlavaOnevisionVideoProcessor,
    VideoMAEConfig,
    VideoMAEModel,
    VideoPrismVisionConfig,
    VideoPrismVisionModel,
    VJEPA2Config,
    VJEPA2Model,
    VJEPA2VideoProcessor,
)
from transformers.image_utils import IMAGENET_DEFAULT_MEAN, IMAGENET_DEFAULT_STD, PILImageResampling

FIXTURES = pathlib.Path(__file__).resolve().parent / "fixtures"
sys.path.insert(0, str(FIXTURES.parents[3] / "python"))
from plannable_tools import convert_weights  # noqa: E402
from plannable_tools.checkpoints import hf_videomae_to_official  # noqa: E402
HISTORY_SEED = 7


def synthetic_histories(batch, seed=HISTORY_SEED, frames=16, size=256):
    """uint8 [batch, frames, size, size, 3] noise from a 32-bit integer hash of the flat index.

    parity.rs has the same function; keep the two in step.
    """
    m = np.uint64(0xFFFFFFFF)
    h = (np.arange(batch * frames * size * size * 3, dtype=np.uint64) + np.uint64(seed) * np.uint64(0x9E3779B9)) & m
    h = (h * np.uint64(2654435761)) & m
    h ^= h >> np.uint64(15)
    h = (h * np.uint64(2246822519)) & m
    h ^= h >> np.uint64(13)
    return (h & np.uint64(0xFF)).astype(np.uint8).reshape(batch, frames, size, size, 3)


def seeded(seed):
    """A random generator of its own, seeded with `seed`."""
    return torch.Generator().manual_seed(seed)


def random_model(model_cls, config, seed):
    """`model_cls(config)` in eval mode, every parameter replaced with seeded random values of a sane scale.

    The default initialisation (zero biases, unit norms and layer scales, zero
    register tokens) would let a loader that mixes those tensors up pass.
    """
    model = model_cls(config)
    gen = seeded(seed)
    with torch.no_grad():
        for name, p in sorted(model.named_parameters()):
            noise = torch.randn(p.shape, generator=gen)
            if name.endswith(
                ("norm1.weight", "norm2.weight", "layernorm.weight", "layernorm_before.weight", "layernorm_after.weight", "lambda1")
            ):
                p.copy_(1.0 + 0.2 * noise)
            elif p.ndim == 1:
                p.copy_(0.2 * noise)
            elif name.endswith(("token", "tokens", "position_embeddings")):
                p.copy_(0.5 * noise)
            else:
                p.copy_(noise / math.sqrt(p[0].numel()))
    return model.eval()


def save_tensors(tensors, path):
    save_file({k: v.contiguous() for k, v in tensors.items()}, path)


def save_folder(model, name, tensors):
    folder = FIXTURES / name
    model.save_pretrained(folder, safe_serialization=True)
    save_tensors(tensors, folder / "reference.safetensors")


def dinov2_processor(shortest_edge=256, crop=224):
    """The processor of facebook/dinov2-large's preprocessor_config.json (the same for the registers model),
    at its sizes unless others are given."""
    return BitImageProcessor(
        size={"shortest_edge": shortest_edge},
        crop_size={"height": crop, "width": crop},
        resample=PILImageResampling.BICUBIC,
        image_mean=IMAGENET_DEFAULT_MEAN,
        image_std=IMAGENET_DEFAULT_STD,
    )


def make_dinov2(name, model_cls, config, seed):
    model = random_model(model_cls, config, seed)
    histories = synthetic_histories(2)
    pixels = dinov2_processor()(images=list(histories[:, -1]), return_tensors="pt")["pixel_values"]
    skip = 1 + getattr(config, "num_register_tokens", 0)
    with torch.no_grad():
        hidden = model(pixel_values=pixels).last_hidden_state
        encode = hidden[:, skip:].reshape(2, 1, 16, 16, config.hidden_size)
        # a non-square input whose grid (3 x 5) differs from the config's (37 x 37)
        pixels_in = torch.randn(2, 3, 42, 70, generator=seeded(seed + 1))
        pixels_out = model(pixel_values=pixels_in).last_hidden_state
    save_folder(model, name, {"encode": encode, "pixels_in": pixels_in, "pixels_out": pixels_out})


def make_vjepa2():
    config = VJEPA2Config(
        patch_size=16,
        crop_size=256,
        frames_per_clip=16,
        tubelet_size=2,
        hidden_size=64,
        num_attention_heads=2,  # head_dim 32: RoPE segments of 10 dims, 2 dims left unrotated
        num_hidden_layers=2,
        mlp_ratio=4.0,
        pred_hidden_size=32,
        pred_num_attention_heads=2,
        pred_num_hidden_layers=1,
        pred_num_mask_tokens=2,
        attn_implementation="eager",
    )
    model = random_model(VJEPA2Model, config, 2)
    histories = synthetic_histories(1)
    processor = VJEPA2VideoProcessor(crop_size=256)
    pixels = processor(videos=list(histories), return_tensors="pt")["pixel_values_videos"]
    with torch.no_grad():
        hidden = model(pixel_values_videos=pixels, skip_predictor=True).last_hidden_state
        encode = hidden.reshape(1, 8, 16, 16, config.hidden_size)
        # 3 frames (odd: the conv drops the last), 64 x 48 pixels
        pixels_in = torch.randn(2, 3, 3, 64, 48, generator=seeded(3))
        pixels_out = model(pixel_values_videos=pixels_in, skip_predictor=True).last_hidden_state
        # one frame: shorter than a tubelet, so the reference repeats it
        single_in = torch.randn(1, 1, 3, 32, 32, generator=seeded(4))
        single_out = model(pixel_values_videos=single_in, skip_predictor=True).last_hidden_state
    tensors = {"encode": encode, "pixels_in": pixels_in, "pixels_out": pixels_out}
    save_folder(model, "vjepa2", dict(tensors, single_in=single_in, single_out=single_out))


def videomaev2_transform(frames, size=224):
    """OpenGVLab/VideoMAEv2's evaluation transform (dataset/datasets.py, VideoClsDataset, mode='validation'):
    video_transforms.Resize(size, 'bilinear') = cv2.resize INTER_LINEAR on the uint8 frames (shortest edge to
    `size`, get_resize_sizes), CenterCrop(size) at int(round((w - size) / 2.)), ClipToTensor (/ 255),
    Normalize(ImageNet mean, std). uint8 [T, H, W, 3] -> float32 [T, 3, size, size]."""
    h, w = frames.shape[1:3]
    if min(h, w) != size:
        oh, ow = (int(size * h / w), size) if w < h else (size, int(size * w / h))
        frames = np.stack([cv2.resize(f, (ow, oh), interpolation=cv2.INTER_LINEAR) for f in frames])
    h, w = frames.shape[1:3]
    top, left = int(round((h - size) / 2.0)), int(round((w - size) / 2.0))
    frames = frames[:, top : top + size, left : left + size]
    x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float() / 255.0
    mean = torch.tensor(IMAGENET_DEFAULT_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_DEFAULT_STD).view(1, 3, 1, 1)
    return (x - mean) / std


def make_videomaev2():
    config = VideoMAEConfig(
        image_size=224,
        patch_size=16,
        num_frames=16,
        tubelet_size=2,
        hidden_size=16,
        num_hidden_layers=2,
        num_attention_heads=2,
        intermediate_size=64,
        layer_norm_eps=1e-6,  # the released models' (partial(nn.LayerNorm, eps=1e-6))
        qv_bias=True,
        use_mean_pooling=False,  # keeps the final layer norm, the `norm` of a checkpoint without fc_norm
        attn_implementation="eager",
    )
    model = random_model(VideoMAEModel, config, 5)
    official = hf_videomae_to_official(model.state_dict(), config.num_hidden_layers)
    with tempfile.TemporaryDirectory() as tmp:
        # shaped like a released file: the state dict under "model", with a prefix and a classifier head
        checkpoint = {"module." + k: v for k, v in official.items()}
        checkpoint["module.head.weight"] = torch.zeros(3, config.hidden_size)
        path = pathlib.Path(tmp) / "videomaev2_tiny.pth"
        torch.save({"model": checkpoint, "epoch": 1}, path)
        convert_weights.convert("videomaev2", path, FIXTURES / "videomaev2", num_heads=config.num_attention_heads)
    pixels = videomaev2_transform(synthetic_histories(1)[0])[None]
    with torch.no_grad():
        out = model(pixel_values=pixels, output_hidden_states=True)
    grid = (1, 8, 14, 14, config.hidden_size)
    unnormed = out.hidden_states[-1]
    assert torch.allclose(model.layernorm(unnormed), out.last_hidden_state)
    tensors = {"encode": out.last_hidden_state.reshape(grid), "encode_unnormed": unnormed.reshape(grid)}
    save_tensors(tensors, FIXTURES / "videomaev2" / "reference.safetensors")


def make_videoprism():
    config = VideoPrismVisionConfig(
        image_size=288,
        num_frames=8,
        tubelet_size=[1, 18, 18],
        hidden_size=16,
        num_attention_heads=2,
        intermediate_size=32,
        num_spatial_layers=2,
        num_temporal_layers=1,
        # the released models cap at 50, far above this tiny model's logits (about 1 in size); a cap of 2
        # bends them, so that the test exercises the cap (the same code path as 50)
        attn_logit_softcapping=2.0,
        attn_implementation="eager",
    )
    model = random_model(VideoPrismVisionModel, config, 6)
    # transformers' VideoPrism processor: LlavaOnevisionVideoProcessor at 288 x 288, rescaled, not normalised
    processor = LlavaOnevisionVideoProcessor(size={"height": 288, "width": 288}, do_normalize=False, do_sample_frames=False)
    frames = synthetic_histories(1)[0][1::2]  # history frames 1, 3, ..., 15
    pixels = processor(videos=[frames], return_tensors="pt")["pixel_values_videos"]
    with torch.no_grad():
        encode = model(pixel_values_videos=pixels).last_hidden_state.reshape(1, 8, 16, 16, config.hidden_size)
        # 3 frames of 36 x 54 pixels: both position tables interpolated (to 3 frames, 2 x 3 patches)
        pixels_in = torch.rand(1, 3, 3, 36, 54, generator=seeded(7))
        pixels_out = model(pixel_values_videos=pixels_in, interpolate_pos_encoding=True).last_hidden_state
    save_folder(model, "videoprism", {"encode": encode, "pixels_in": pixels_in, "pixels_out": pixels_out})


def make_preprocess():
    """Reference processor outputs: the two real transforms, and two small odd-sized cases."""
    frames = synthetic_histories(1)[0]
    small_image = synthetic_histories(1, seed=11, frames=2, size=48)[0][:, 3:40, :45]  # 2 x 37 x 45
    small_video = synthetic_histories(1, seed=12, frames=3, size=32)[0][:, :30, :26]  # 3 x 30 x 26
    out = {
        "dinov2": dinov2_processor()(images=[frames[-1]], return_tensors="pt")["pixel_values"],
        "vjepa2": VJEPA2VideoProcessor(crop_size=256)(videos=[frames[-2:]], return_tensors="pt")[
            "pixel_values_videos"
        ][0],
        "small_image_in": torch.from_numpy(np.ascontiguousarray(small_image)),
        "small_image": dinov2_processor(32, 28)(images=list(small_image), return_tensors="pt")["pixel_values"],
        "small_video_in": torch.from_numpy(np.ascontiguousarray(small_video)),
        "small_video": VJEPA2VideoProcessor(crop_size=20)(videos=[small_video], return_tensors="pt")[
            "pixel_values_videos"
        ][0],
        # VideoMAEv2: the last frame resized 256 -> 224 by OpenCV (uint8, before normalisation), and
        # the whole transform on 30 x 26 frames (resized to 25 x 22, cropped at round(1.5) = 2)
        "videomaev2_resized": torch.from_numpy(cv2.resize(frames[-1], (224, 224), interpolation=cv2.INTER_LINEAR)),
        "videomaev2_small": videomaev2_transform(small_video, size=22),
    }
    save_tensors(out, FIXTURES / "preprocess.safetensors")


def main():
    torch.manual_seed(0)
    FIXTURES.mkdir(exist_ok=True)
    dinov2_sizes = dict(
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=2,
        mlp_ratio=4,
        patch_size=14,
        image_size=518,  # as the real checkpoints: 37 x 37 positions, interpolated to 16 x 16 at 224 px
        attn_implementation="eager",
    )
    make_dinov2("dinov2", Dinov2Model, Dinov2Config(**dinov2_sizes), 0)
    make_dinov2(
        "dinov2_with_registers",
        Dinov2WithRegistersModel,
        Dinov2WithRegistersConfig(num_register_tokens=4, **dinov2_sizes),
        1,
    )
    make_vjepa2()
    make_videomaev2()
    make_videoprism()
    make_preprocess()
    sizes = {str(p.relative_to(FIXTURES)): p.stat().st_size for p in sorted(FIXTURES.rglob("*")) if p.is_file()}
    print(json.dumps(sizes, indent=1), "total", sum(sizes.values()))


if __name__ == "__main__":
    main()
