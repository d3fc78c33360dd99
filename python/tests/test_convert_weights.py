"""plannable_tools.convert_weights on random checkpoints with the official key names (plannable_tools.checkpoints).

The Rust side (load and encode what the converter writes) is tested in
crates/plannable-encoders/tests/convert_weights.rs; here: what is kept,
dropped and inferred, the refusals, and the Flax -> PyTorch layout maths of
VideoPrism against the Flax formulas themselves.
"""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from plannable_tools import checkpoints, convert_weights
from plannable_tools.convert_weights import ConversionError, convert


def converted(tmp_path, encoder, **kwargs):
    name = {"videomaev2": "ckpt.pth", "vjepa2.1": "ckpt.pt", "videoprism": "ckpt.npz"}[encoder]
    source = checkpoints.write(encoder, tmp_path / name)
    config = convert(encoder, source, tmp_path / "out", **kwargs)
    assert json.loads((tmp_path / "out" / "config.json").read_text()) == config
    return config, load_file(str(tmp_path / "out" / "model.safetensors")), source


def test_videomaev2_keeps_the_encoder_under_its_official_names(tmp_path):
    config, tensors, source = converted(tmp_path, "videomaev2", num_heads=2)
    assert {k for k in tensors if not k.startswith("blocks.")} == {
        "patch_embed.proj.weight",
        "patch_embed.proj.bias",
        "fc_norm.weight",
        "fc_norm.bias",
    }
    assert "blocks.1.attn.q_bias" in tensors and "blocks.1.attn.k_bias" not in tensors
    original = torch.load(source, weights_only=True)["model"]
    assert torch.equal(tensors["blocks.0.attn.qkv.weight"], original["module.blocks.0.attn.qkv.weight"])
    assert config["converted_from"]["entry"] == "model"
    assert config["converted_from"]["dropped"] == ["head.bias", "head.weight"]
    expected = dict(embed_dim=16, depth=2, num_heads=2, mlp_hidden_dim=64, patch_size=16, tubelet_size=2)
    assert {k: config[k] for k in expected} == expected
    assert config["use_mean_pooling"] and config["qkv_bias"] and config["img_size"] == 224


def test_a_pretraining_checkpoint_gives_its_encoder_and_final_norm(tmp_path):
    state = checkpoints.videomaev2_checkpoint(width=16, depth=1, mlp=64)["model"]
    encoder = {"encoder." + k[len("module.") :]: v for k, v in state.items() if "fc_norm" not in k and "head" not in k}
    encoder["encoder.norm.weight"], encoder["encoder.norm.bias"] = torch.ones(16), torch.zeros(16)
    decoder = {"decoder.blocks.0.mlp.fc1.weight": torch.zeros(4, 8), "mask_token": torch.zeros(1, 1, 8)}
    path = tmp_path / "pretrain.pth"
    torch.save({"model": {**encoder, **decoder}}, path)
    config = convert("videomaev2", path, tmp_path / "out", num_heads=2)
    assert not config["use_mean_pooling"]
    assert "norm.weight" in load_file(str(tmp_path / "out" / "model.safetensors"))


def test_vjepa21_takes_ema_encoder_and_cleans_the_names(tmp_path):
    config, tensors, _ = converted(tmp_path, "vjepa2.1", num_heads=2)
    assert config["converted_from"]["entry"] == "ema_encoder"
    assert all(not k.startswith(("module.", "backbone.")) for k in tensors)
    assert {"patch_embed_img.proj.weight", "video_mod_embed", "norms_block.3.weight", "blocks.1.attn.qkv.bias"} <= set(
        tensors
    )
    assert config["img_temporal_dim_size"] == 1 and config["modality_embedding"]
    assert config["num_output_norms"] == 4 and config["img_size"] == 384 and config["embed_dim"] == 24


def test_vjepa21_heads_come_from_the_released_widths(tmp_path):
    checkpoints.write("vjepa2.1", tmp_path / "c.pt")
    with pytest.raises(ConversionError, match="width 24 is not a released size.*--num-heads"):
        convert("vjepa2.1", tmp_path / "c.pt", tmp_path / "out")
    state = checkpoints.vjepa21_checkpoint(width=1024, depth=1, mlp=8)
    torch.save({"target_encoder": state["target_encoder"]}, tmp_path / "l.pt")
    config = convert("vjepa2.1", tmp_path / "l.pt", tmp_path / "out")
    assert config["num_heads"] == 16 and config["converted_from"]["entry"] == "target_encoder"


def test_videoprism_maps_flax_to_the_transformers_layout(tmp_path):
    config, tensors, source = converted(tmp_path, "videoprism")
    flat = dict(np.load(source))
    assert config["converted_from"]["dropped"] == []
    expected = dict(hidden_size=16, num_attention_heads=2, intermediate_size=32, num_frames=8, image_size=288)
    assert {k: config[k] for k in expected} == expected
    assert (config["num_spatial_layers"], config["num_temporal_layers"]) == (2, 1)
    root = "params/spatial_encoder/transformers_stack/x_layers/"
    x = torch.randn(5, 16, dtype=torch.float64)
    # Flax attention projection: einsum('...D,DNH->...NH', x, w) + b, flattened over (N, H).
    w, b = flat[root + "self_attention/key/w"][1], flat[root + "self_attention/key/b"][1]
    flax = np.einsum("td,dnh->tnh", x.numpy(), w) + b
    ours = torch.nn.functional.linear(
        x,
        tensors["spatial_layers.1.attention.k_proj.weight"].double(),
        tensors["spatial_layers.1.attention.k_proj.bias"].double(),
    )
    np.testing.assert_allclose(ours.numpy(), flax.reshape(5, -1), rtol=1e-6, atol=1e-6)
    # Flax output projection: einsum('...NH,DNH->...D', y, w) + b.
    y = torch.randn(5, 2, 8, dtype=torch.float64)
    w, b = flat[root + "self_attention/post/w"][0], flat[root + "self_attention/post/b"][0]
    flax = np.einsum("tnh,dnh->td", y.numpy(), w) + b
    ours = torch.nn.functional.linear(
        y.reshape(5, 16),
        tensors["spatial_layers.0.attention.o_proj.weight"].double(),
        tensors["spatial_layers.0.attention.o_proj.bias"].double(),
    )
    np.testing.assert_allclose(ours.numpy(), flax, rtol=1e-6, atol=1e-6)
    # Flax patches: '(m p)(n q) c -> (m n)(p q c)' then a dense layer; ours a Conv3d of tubelet 1.
    image = torch.rand(1, 36, 36, 3, dtype=torch.float64)
    patches = image.reshape(1, 2, 18, 2, 18, 3).permute(0, 1, 3, 2, 4, 5).reshape(1, 4, 18 * 18 * 3)
    flax = patches.numpy() @ flat["params/patch_projection/linear/kernel"] + flat["params/patch_projection/linear/bias"]
    conv = torch.nn.functional.conv3d(
        image.permute(0, 3, 1, 2)[:, :, None],
        tensors["spatial_embeddings.patch_embeddings.projection.weight"].double(),
        tensors["spatial_embeddings.patch_embeddings.projection.bias"].double(),
        stride=(1, 18, 18),
    )
    np.testing.assert_allclose(conv.flatten(2).transpose(1, 2).numpy(), flax, rtol=1e-6, atol=1e-6)


def test_the_videoprism_folder_loads_in_transformers(tmp_path):
    transformers = pytest.importorskip("transformers")
    converted(tmp_path, "videoprism")
    model, info = transformers.VideoPrismVisionModel.from_pretrained(tmp_path / "out", output_loading_info=True)
    assert not info["missing_keys"] and not info["unexpected_keys"]
    out = model(pixel_values_videos=torch.rand(1, 8, 3, 288, 288)).last_hidden_state
    assert out.shape == (1, 8 * 256, 16)


def test_pickles_beyond_tensors_are_refused_unless_allowed(tmp_path):
    path = tmp_path / "odd.pt"
    state = checkpoints.vjepa21_checkpoint(width=24, depth=1, mlp=8)
    state["args"] = ValueError("a Python object, not a tensor")
    torch.save(state, path)
    with pytest.raises(ConversionError, match="--allow-pickle"):
        convert("vjepa2.1", path, tmp_path / "out", num_heads=2)
    config = convert("vjepa2.1", path, tmp_path / "out", num_heads=2, allow_pickle=True)
    assert config["depth"] == 1


@pytest.mark.parametrize(
    "encoder, payload, message",
    [
        ("videomaev2", {"model": {"blocks.0.x": torch.zeros(1)}}, "not a VideoMAEv2 ViT checkpoint"),
        ("vjepa2.1", {"encoder": {}}, "no ema_encoder or target_encoder"),
        ("videomaev2", [1, 2], "does not hold a state dict"),
    ],
)
def test_other_files_are_refused_with_a_reason(tmp_path, encoder, payload, message):
    torch.save(payload, tmp_path / "x.pt")
    with pytest.raises(ConversionError, match=message):
        convert(encoder, tmp_path / "x.pt", tmp_path / "out")


def test_unsupported_variants_are_named(tmp_path):
    state = checkpoints.videomaev2_checkpoint(width=16, depth=1, mlp=64)
    state["model"]["module.blocks.0.gamma_1"] = torch.ones(16)
    torch.save(state, tmp_path / "x.pth")
    with pytest.raises(ConversionError, match="layer scale"):
        convert("videomaev2", tmp_path / "x.pth", tmp_path / "out", num_heads=2)


def test_the_command_line_exits_2_with_one_line(tmp_path, capsys):
    torch.save({"model": {}}, tmp_path / "x.pt")
    code = convert_weights.main(
        ["--encoder", "videomaev2", "--input", str(tmp_path / "x.pt"), "--out", str(tmp_path / "o")]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
