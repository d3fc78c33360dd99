"""A PyTorch reference of the released V-JEPA 2-AC world model, for the Rust port's parity tests.

    python -m plannable_tools.vjepa2_ac_reference --out DIR

Written from facebookresearch/vjepa2 at commit c2963a4 (MIT licence), torch
only (no timm, no xformers): `src/models/ac_predictor.py`
(`VisionTransformerPredictorAC`), `src/models/utils/modules.py`
(`ACRoPEAttention`, `ACBlock`, `RoPEAttention`, `Block`, `MLP`,
`rotate_queries_or_keys`, `build_action_block_causal_attention_mask`),
`src/models/vision_transformer.py` (`VisionTransformer` with RoPE, the
encoder), `notebooks/utils/world_model_wrapper.py` (`encode`, `step_predictor`),
`notebooks/utils/mpc_utils.py` (`compute_new_pose`, the rollout of `cem`'s
`sample_action_traj` with given actions) and `app/vjepa_droid/droid.py`
(`poses_to_diffs`). The modules keep the official parameter names, so their
state dicts are what the released checkpoint holds. Evaluation only: dropout
and drop-path are identities (their rates are 0 in the release), the
`mask` argument (token subsets) is left out, and the attention runs through
`F.scaled_dot_product_attention` exactly as the reference does.

`--out DIR` writes, for a tiny model (img 64, patch 16: a 4 x 4 grid; head
width 64 in both networks, so the 20/20/20 + 4 RoPE split is exercised):

  DIR/official.pt              {"encoder", "predictor"} state dicts with
                               `module.backbone.` names, like a release
  DIR/reference.safetensors    inputs and outputs (see `cases`)
"""

import argparse
import math
import pathlib

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from scipy.spatial.transform import Rotation

#: The tiny sizes of the parity test.
TINY = dict(
    img_size=64,
    patch_size=16,
    tubelet_size=2,
    num_frames=16,
    encoder=dict(embed_dim=192, depth=2, num_heads=3, mlp_ratio=48 / 11),
    predictor=dict(predictor_embed_dim=128, depth=2, num_heads=2, mlp_ratio=4.0),
)


def build_action_block_causal_attention_mask(T, H, W, add_tokens=1):
    n_t = add_tokens + H * W
    mask = torch.zeros(T * n_t, T * n_t).bool()
    for t1 in range(T):
        for t2 in range(0, t1 + 1):  # local_window_time = T: every earlier frame
            mask[t1 * n_t : (t1 + 1) * n_t, t2 * n_t : (t2 + 1) * n_t] = True
    return mask


def rotate_queries_or_keys(x, pos):
    """The reference's RoPE on the last dim of x [B, heads, N, D], with its frequency-tiling quirk kept."""
    d = x.size(-1)
    omega = torch.arange(d // 2, dtype=x.dtype, device=x.device)
    omega /= d / 2.0
    omega = 1.0 / 10000**omega
    freq = torch.einsum("..., f -> ... f", pos.to(x.dtype), omega)
    emb_sin = freq.sin().squeeze(-1).repeat(1, 1, 1, 2)  # tiled [w0..w9, w0..w9], not interleaved
    emb_cos = freq.cos().squeeze(-1).repeat(1, 1, 1, 2)
    y = x.unflatten(-1, (-1, 2))
    y1, y2 = y.unbind(dim=-1)
    y = torch.stack((-y2, y1), dim=-1).flatten(-2)
    return (x * emb_cos) + (y * emb_sin)


def separate_positions(ids, h, w):
    per_frame = h * w
    frame = ids // per_frame
    height = (ids - per_frame * frame) // w
    width = (ids - per_frame * frame) - w * height
    return 1.0 * frame, 1.0 * height, 1.0 * width


class MLP(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


def rotate_three_axes(q, k, d_dim, positions):
    """Rotates q and k on [0, d), [d, 2d), [2d, 3d) by the depth, height and width positions; the rest stays."""
    qs, ks, s = [], [], 0
    for pos in positions:
        qs.append(rotate_queries_or_keys(q[..., s : s + d_dim], pos=pos))
        ks.append(rotate_queries_or_keys(k[..., s : s + d_dim], pos=pos))
        s += d_dim
    if s < q.size(-1):
        qs.append(q[..., s:])
        ks.append(k[..., s:])
    return torch.cat(qs, dim=-1), torch.cat(ks, dim=-1)


class ACRoPEAttention(nn.Module):
    def __init__(self, dim, num_heads, qkv_bias=True, grid_size=16):
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        self.d_dim = int(2 * ((self.head_dim // 3) // 2))
        self.grid_size = grid_size

    def forward(self, x, attn_mask, T, H, W, action_tokens):
        B, N, C = x.size()
        d_mask, h_mask, w_mask = separate_positions(torch.arange(int(T * H * W), device=x.device), H, W)
        h_mask *= self.grid_size / H
        w_mask *= self.grid_size / W
        x = x.view(B, -1, action_tokens + H * W, C)
        action_q, action_k, action_v = [], [], []
        for i in range(action_tokens):
            a = x[:, :, i : i + 1, :].flatten(1, 2)
            qkv = self.qkv(a).unflatten(-1, (3, self.num_heads, -1)).permute(2, 0, 3, 1, 4)
            q, k, v = qkv[0], qkv[1], qkv[2]
            t = torch.arange(T, device=x.device)
            qd = rotate_queries_or_keys(q[..., : self.d_dim], pos=t)
            kd = rotate_queries_or_keys(k[..., : self.d_dim], pos=t)
            action_q.append(torch.cat([qd, q[..., self.d_dim :]], dim=-1).view(B, self.num_heads, T, 1, -1))
            action_k.append(torch.cat([kd, k[..., self.d_dim :]], dim=-1).view(B, self.num_heads, T, 1, -1))
            action_v.append(v.view(B, self.num_heads, T, 1, -1))
        action_q = torch.cat(action_q, dim=3).flatten(2, 3)
        action_k = torch.cat(action_k, dim=3).flatten(2, 3)
        action_v = torch.cat(action_v, dim=3).flatten(2, 3)
        x = x[:, :, action_tokens:, :].flatten(1, 2)

        qkv = self.qkv(x).unflatten(-1, (3, self.num_heads, -1)).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        q, k = rotate_three_axes(q, k, self.d_dim, (d_mask, h_mask, w_mask))

        def merge(tx, ta):
            tx = tx.view(B, self.num_heads, T, H * W, -1)
            ta = ta.view(B, self.num_heads, T, action_tokens, -1)
            return torch.cat([ta, tx], dim=3).flatten(2, 3)

        q, k, v = merge(q, action_q), merge(k, action_k), merge(v, action_v)
        x = F.scaled_dot_product_attention(q, k, v, dropout_p=0.0, is_causal=False, attn_mask=attn_mask)
        return self.proj(x.transpose(1, 2).reshape(B, N, C))


class ACBlock(nn.Module):
    def __init__(self, dim, num_heads, mlp_ratio, grid_size, eps=1e-6):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = ACRoPEAttention(dim, num_heads, qkv_bias=True, grid_size=grid_size)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = MLP(dim, int(dim * mlp_ratio))

    def forward(self, x, attn_mask, T, H, W, action_tokens):
        x = x + self.attn(self.norm1(x), attn_mask=attn_mask, T=T, H=H, W=W, action_tokens=action_tokens)
        return x + self.mlp(self.norm2(x))


class VisionTransformerPredictorAC(nn.Module):
    """`vit_ac_predictor` (use_rope, is_frame_causal, no extrinsics, GELU MLP, LayerNorm eps 1e-6)."""

    def __init__(
        self,
        img_size,
        patch_size,
        num_frames,
        tubelet_size,
        embed_dim,
        predictor_embed_dim,
        depth,
        num_heads,
        mlp_ratio=4.0,
        action_embed_dim=7,
    ):
        super().__init__()
        self.predictor_embed = nn.Linear(embed_dim, predictor_embed_dim)
        self.action_encoder = nn.Linear(action_embed_dim, predictor_embed_dim)
        self.state_encoder = nn.Linear(action_embed_dim, predictor_embed_dim)
        self.extrinsics_encoder = nn.Linear(action_embed_dim - 1, predictor_embed_dim)
        self.grid_height = self.grid_width = img_size // patch_size
        self.predictor_blocks = nn.ModuleList(
            [ACBlock(predictor_embed_dim, num_heads, mlp_ratio, self.grid_height) for _ in range(depth)]
        )
        self.predictor_norm = nn.LayerNorm(predictor_embed_dim, eps=1e-6)
        self.predictor_proj = nn.Linear(predictor_embed_dim, embed_dim)
        self.attn_mask = build_action_block_causal_attention_mask(
            num_frames // tubelet_size, self.grid_height, self.grid_width, add_tokens=2
        )

    def forward(self, x, actions, states):
        x = self.predictor_embed(x)
        B, n_ctxt, D = x.size()
        hw = self.grid_height * self.grid_width
        T = n_ctxt // hw
        s = self.state_encoder(states).unsqueeze(2)
        a = self.action_encoder(actions).unsqueeze(2)
        x = torch.cat([a, s, x.view(B, T, hw, D)], dim=2).flatten(1, 2)
        attn_mask = self.attn_mask[: x.size(1), : x.size(1)].to(x.device)
        for blk in self.predictor_blocks:
            x = blk(x, attn_mask=attn_mask, T=T, H=self.grid_height, W=self.grid_width, action_tokens=2)
        x = x.view(B, T, 2 + hw, D)[:, :, 2:, :].flatten(1, 2)
        return self.predictor_proj(self.predictor_norm(x))


class RoPEAttention(nn.Module):
    """The encoder's attention (`RoPEAttention` with T, H_patches, W_patches given: handle_nonsquare_inputs)."""

    def __init__(self, dim, num_heads, qkv_bias=True):
        super().__init__()
        self.num_heads = num_heads
        self.head_dim = dim // num_heads
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        self.d_dim = int(2 * ((self.head_dim // 3) // 2))

    def forward(self, x, T, H, W):
        B, N, C = x.size()
        qkv = self.qkv(x).unflatten(-1, (3, self.num_heads, -1)).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        positions = separate_positions(torch.arange(int(T * H * W), device=x.device), H, W)
        q, k = rotate_three_axes(q, k, self.d_dim, positions)
        x = F.scaled_dot_product_attention(q, k, v, dropout_p=0.0)
        return self.proj(x.transpose(1, 2).reshape(B, N, C))


class Block(nn.Module):
    def __init__(self, dim, num_heads, mlp_ratio, eps=1e-6):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = RoPEAttention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = MLP(dim, int(dim * mlp_ratio))

    def forward(self, x, T, H, W):
        x = x + self.attn(self.norm1(x), T=T, H=H, W=W)
        return x + self.mlp(self.norm2(x))


class PatchEmbed3D(nn.Module):
    def __init__(self, patch_size, tubelet_size, in_chans, embed_dim):
        super().__init__()
        self.proj = nn.Conv3d(
            in_chans,
            embed_dim,
            kernel_size=(tubelet_size, patch_size, patch_size),
            stride=(tubelet_size, patch_size, patch_size),
        )

    def forward(self, x):
        return self.proj(x).flatten(2).transpose(1, 2)


class VisionTransformer(nn.Module):
    """`vit_giant_xformers`'s architecture at any size: Conv3d tubelets, RoPE blocks, final `norm`."""

    def __init__(self, patch_size, tubelet_size, embed_dim, depth, num_heads, mlp_ratio, in_chans=3):
        super().__init__()
        self.patch_size, self.tubelet_size = patch_size, tubelet_size
        self.patch_embed = PatchEmbed3D(patch_size, tubelet_size, in_chans, embed_dim)
        self.blocks = nn.ModuleList([Block(embed_dim, num_heads, mlp_ratio) for _ in range(depth)])
        self.norm = nn.LayerNorm(embed_dim, eps=1e-6)

    def forward(self, x):
        _, _, T, H, W = x.shape
        T, H, W = T // self.tubelet_size, H // self.patch_size, W // self.patch_size
        x = self.patch_embed(x)
        for blk in self.blocks:
            x = blk(x, T=T, H=H, W=W)
        return self.norm(x)


def build(sizes=TINY, seed=0):
    """The encoder and predictor at `sizes`, with seeded random parameters of a sane scale, in eval mode."""
    e, p = sizes["encoder"], sizes["predictor"]
    encoder = VisionTransformer(sizes["patch_size"], sizes["tubelet_size"], **e)
    predictor = VisionTransformerPredictorAC(
        img_size=sizes["img_size"],
        patch_size=sizes["patch_size"],
        num_frames=sizes["num_frames"],
        tubelet_size=sizes["tubelet_size"],
        embed_dim=e["embed_dim"],
        **p,
    )
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in (encoder, predictor):
            for name, param in module.named_parameters():
                if name.endswith("bias"):
                    param.copy_(0.2 * torch.randn(param.shape, generator=gen))
                elif param.ndim == 1:  # layer norm weights
                    param.copy_(1.0 + 0.2 * torch.randn(param.shape, generator=gen))
                else:
                    fan_in = math.prod(param.shape[1:])
                    param.copy_(torch.randn(param.shape, generator=gen) / math.sqrt(fan_in))
    return encoder.eval(), predictor.eval()


def normalize_reps(h):
    """`F.layer_norm(h, (D,))`: no affine, eps 1e-5 (normalize_reps=True)."""
    return F.layer_norm(h, (h.size(-1),))


def encode(encoder, images):
    """world_model_wrapper.encode on normalized images [N, C, H, W]: each repeated to a 2-frame tubelet."""
    clip = images.unsqueeze(2).repeat(1, 1, 2, 1, 1)
    return normalize_reps(encoder(clip))


def compute_new_pose(pose, action):
    """mpc_utils.compute_new_pose on [B, 7] numpy arrays."""
    new_xyz = pose[:, :3] + action[:, :3]
    new_angle = np.stack(
        [
            Rotation.from_matrix(
                Rotation.from_euler("xyz", d, degrees=False).as_matrix()
                @ Rotation.from_euler("xyz", t, degrees=False).as_matrix()
            ).as_euler("xyz", degrees=False)
            for t, d in zip(pose[:, 3:6], action[:, 3:6])
        ]
    )
    new_closedness = np.clip(pose[:, -1:] + action[:, -1:], 0, 1)
    return np.concatenate([new_xyz, new_angle, new_closedness], axis=-1)


def poses_to_diffs(poses):
    """droid.py's poses_to_diffs: [T, 7] states -> [T-1, 7] actions."""
    matrices = [Rotation.from_euler("xyz", t, degrees=False).as_matrix() for t in poses[:, 3:6]]
    if len(matrices) < 2:
        return np.zeros((0, 7), dtype=poses.dtype)
    angle = np.stack(
        [Rotation.from_matrix(matrices[t + 1] @ matrices[t].T).as_euler("xyz") for t in range(len(matrices) - 1)]
    )
    return np.concatenate([poses[1:, :3] - poses[:-1, :3], angle, poses[1:, -1:] - poses[:-1, -1:]], axis=1)


def rollout(predictor, context, context_states, context_actions, candidates):
    """cem's sample_action_traj with given candidate actions [B, K, 7], from context latents [C, N, D]
    (layer-normed), context states [C, 7] and the C - 1 actions between them: [B, K, N, D] imagined latents."""
    B, K, _ = candidates.shape
    frames = context[None].repeat(B, 1, 1, 1)
    states = context_states[None].repeat(B, 1, 1)
    actions = context_actions[None].repeat(B, 1, 1)
    out = []
    for h in range(K):
        actions = torch.cat([actions, candidates[:, h : h + 1]], dim=1)
        # world_model_wrapper.step_predictor
        n = frames.size(2)
        nxt = normalize_reps(predictor(frames.flatten(1, 2), actions, states)[:, -n:])
        pose = compute_new_pose(states[:, -1].double().numpy(), actions[:, -1].double().numpy())
        frames = torch.cat([frames, nxt[:, None]], dim=1)
        states = torch.cat([states, torch.from_numpy(pose).to(states.dtype)[:, None]], dim=1)
        out.append(nxt)
    return torch.stack(out, dim=1), states


def random_states(gen, n):
    """[n, 7] plausible robot states: xyz, euler xyz (away from gimbal lock), gripper in [0, 1]."""
    xyz = 0.3 * torch.randn(n, 3, generator=gen)
    angles = torch.rand(n, 3, generator=gen) * torch.tensor([6.0, 2.4, 6.0]) - torch.tensor([3.0, 1.2, 3.0])
    grip = torch.rand(n, 1, generator=gen)
    return torch.cat([xyz, angles, grip], dim=1)


def cases(encoder, predictor, sizes=TINY, seed=1):
    """The reference tensors, by name."""
    gen = torch.Generator().manual_seed(seed)
    grid = sizes["img_size"] // sizes["patch_size"]
    n, e = grid * grid, sizes["encoder"]["embed_dim"]
    out = {}
    with torch.no_grad():
        for T in (1, 3):
            x = torch.randn(2, T * n, e, generator=gen)
            a = 0.1 * torch.randn(2, T, 7, generator=gen)
            s = random_states(gen, 2 * T).view(2, T, 7)
            out[f"predict_t{T}_z"], out[f"predict_t{T}_actions"], out[f"predict_t{T}_states"] = x, a, s
            out[f"predict_t{T}_out"] = predictor(x, a, s)
        images = torch.randn(3, 3, sizes["img_size"], sizes["img_size"], generator=gen)
        out["encode_images"], out["encode_out"] = images, encode(encoder, images)
        # The full path on uint8 frames [N, H, W, 3] of the image size: /255, ImageNet mean and std.
        frames = torch.randint(0, 256, (2, sizes["img_size"], sizes["img_size"], 3), generator=gen, dtype=torch.uint8)
        mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
        std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
        pixels = (frames.permute(0, 3, 1, 2).float() / 255.0 - mean) / std
        out["frames"], out["frames_out"] = frames, encode(encoder, pixels)
        # Rollouts: C = 1 and C = 2 context frames, K = 3 candidate steps, B = 4.
        for C in (1, 2):
            context = normalize_reps(torch.randn(C, n, e, generator=gen))
            states = random_states(gen, C)
            actions = torch.from_numpy(poses_to_diffs(states.double().numpy())).float()
            candidates = 0.05 * torch.randn(4, 3, 7, generator=gen)
            candidates[:, :, 6] = 0.6 * torch.randn(4, 3, generator=gen)  # the gripper clip is exercised
            imagined, final_states = rollout(predictor, context, states, actions, candidates)
            for name, value in (
                ("context", context),
                ("states", states),
                ("actions", actions),
                ("candidates", candidates),
                ("out", imagined),
                ("out_states", final_states),
            ):
                out[f"rollout_c{C}_{name}"] = value
    states = random_states(gen, 9).double()
    out["diffs_states"], out["diffs_out"] = states, torch.from_numpy(poses_to_diffs(states.numpy()))
    pose, action = random_states(gen, 16).double(), 0.3 * torch.randn(16, 7, generator=gen).double()
    out["pose_in"], out["pose_action"] = pose, action
    out["pose_out"] = torch.from_numpy(compute_new_pose(pose.numpy(), action.numpy()))
    return out


def checkpoint(encoder, predictor):
    """The state dicts as the released `.pt` holds them (`module.backbone.` names)."""
    prefixed = lambda m: {"module.backbone." + k: v.clone() for k, v in m.state_dict().items()}  # noqa: E731
    return {"encoder": prefixed(encoder), "predictor": prefixed(predictor), "epoch": 1}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m plannable_tools.vjepa2_ac_reference")
    parser.add_argument("--out", required=True, type=pathlib.Path)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from safetensors.torch import save_file

    torch.manual_seed(args.seed)
    encoder, predictor = build(seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    torch.save(checkpoint(encoder, predictor), args.out / "official.pt")
    tensors = {k: v.contiguous() for k, v in cases(encoder, predictor, seed=args.seed + 1).items()}
    save_file(tensors, str(args.out / "reference.safetensors"))
    print(args.out)


if __name__ == "__main__":
    main()
