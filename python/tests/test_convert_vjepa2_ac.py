"""plannable_tools.convert_weights --encoder vjepa2-ac on a tiny random V-JEPA 2-AC checkpoint.

The checkpoint comes from plannable_tools.vjepa2_ac_reference (the reference
modules, official parameter names, `module.backbone.` prefixes as a release);
the Rust side (loading, parity) is crates/plannable-encoders/tests/vjepa2_ac.rs.
"""

import json

import pytest
import torch
from safetensors.torch import load_file

from plannable_tools import convert_weights, vjepa2_ac_reference
from plannable_tools.convert_weights import ConversionError, convert


@pytest.fixture
def official(tmp_path):
    encoder, predictor = vjepa2_ac_reference.build()
    path = tmp_path / "vjepa2-ac-tiny.pt"
    torch.save(vjepa2_ac_reference.checkpoint(encoder, predictor), path)
    return path, encoder, predictor


def test_the_encoder_and_predictor_go_to_two_files_under_their_official_names(tmp_path, official):
    path, encoder, predictor = official
    config = convert("vjepa2-ac", path, tmp_path / "out", num_heads=3, image_size=64)
    assert json.loads((tmp_path / "out" / "config.json").read_text()) == config
    enc = load_file(str(tmp_path / "out" / "model.safetensors"))
    pred = load_file(str(tmp_path / "out" / "predictor.safetensors"))
    assert set(enc) == set(encoder.state_dict()) and set(pred) == set(predictor.state_dict())
    for name, value in predictor.state_dict().items():
        assert torch.equal(pred[name], value), name
    assert torch.equal(enc["blocks.1.attn.qkv.weight"], encoder.state_dict()["blocks.1.attn.qkv.weight"])
    expected = dict(
        model_type="vjepa2_ac",
        img_size=64,
        patch_size=16,
        tubelet_size=2,
        embed_dim=192,
        depth=2,
        num_heads=3,
        mlp_hidden_dim=int(192 * 48 / 11),
        qkv_bias=True,
        normalize_reps_eps=1e-5,
    )
    assert {k: config[k] for k in expected} == expected
    assert config["predictor"] == dict(
        embed_dim=192,
        predictor_embed_dim=128,
        depth=2,
        num_heads=2,
        mlp_hidden_dim=512,
        qkv_bias=True,
        layer_norm_eps=1e-6,
        action_dim=7,
        state_dim=7,
        grid_height=4,
        grid_width=4,
        max_frames=32,
        use_extrinsics=False,
    )
    assert config["converted_from"]["entry"] == "encoder, predictor"


def test_the_released_widths_give_the_released_heads_and_sizes(tmp_path):
    sizes = dict(
        vjepa2_ac_reference.TINY,
        encoder=dict(embed_dim=1408, depth=1, num_heads=22, mlp_ratio=0.01),
        predictor=dict(predictor_embed_dim=1024, depth=1, num_heads=16, mlp_ratio=0.01),
    )
    encoder, predictor = vjepa2_ac_reference.build(sizes)
    torch.save(vjepa2_ac_reference.checkpoint(encoder, predictor), tmp_path / "g.pt")
    config = convert("vjepa2-ac", tmp_path / "g.pt", tmp_path / "out")
    assert (config["num_heads"], config["img_size"]) == (22, 256)
    assert config["predictor"]["num_heads"] == 16
    assert (config["predictor"]["grid_height"], config["predictor"]["grid_width"]) == (16, 16)


@pytest.mark.parametrize(
    "payload, message",
    [
        ({"encoder": {"x": torch.zeros(1)}}, "no `encoder` and `predictor` state dicts"),
        ({"encoder": {"x": torch.zeros(1)}, "predictor": {"y": torch.zeros(1)}}, "not a V-JEPA 2 encoder"),
        ([1], "no `encoder` and `predictor`"),
    ],
)
def test_other_files_are_refused_with_a_reason(tmp_path, payload, message):
    torch.save(payload, tmp_path / "x.pt")
    with pytest.raises(ConversionError, match=message):
        convert("vjepa2-ac", tmp_path / "x.pt", tmp_path / "out")


def test_a_mismatched_latent_width_is_refused(tmp_path, official):
    path, _, _ = official
    ckpt = torch.load(path, weights_only=True)
    ckpt["predictor"]["module.backbone.predictor_embed.weight"] = torch.zeros(128, 100)
    torch.save(ckpt, tmp_path / "bad.pt")
    with pytest.raises(ConversionError, match="100-d latents but the encoder makes 192-d"):
        convert("vjepa2-ac", tmp_path / "bad.pt", tmp_path / "out", num_heads=3)


def test_the_command_line_exits_2_with_one_line(tmp_path, capsys):
    torch.save({"encoder": {}}, tmp_path / "x.pt")
    code = convert_weights.main(["--encoder", "vjepa2-ac", "--input", str(tmp_path / "x.pt"), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and err.count("\n") == 1
