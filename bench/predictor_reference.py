"""The predictor of crates/plannable-model/src/predictor.rs in plain PyTorch eager.

The reference side of `plannable bench predictor`: the same architecture
(per step N visual tokens plus one action token; pre-norm blocks; rotary time
encoding of queries and keys; block-causal attention within a sliding window of
`history` steps; residual readout z + head(norm(h)); KV-cached rollout), loaded
from the checkpoints the Rust side wrote (`<models>/tokens-<n>/model.safetensors`
and `config.json`; VarStore names = module names here).

It answers requests, one JSON object a line on stdin, with one JSON line on
stdout (after a first line naming the torch version), so that the Rust side
can take turns with it:

- {"op": "check", "tokens": n}: roll out the saved inputs of
  `<models>/tokens-<n>/check.safetensors`; the largest difference to the Rust
  rollout saved there;
- {"op": "decision", "tokens": n, "horizon": k}: the milliseconds of one CEM
  decision, `iterations` cached rollouts of `candidates` x k blocks from a
  batch-1 history without gradients (the first request of a case warms up
  with one rollout first);
- {"op": "decision-rerun", "tokens": n, "horizon": k}: the same decision the
  way common research planners imagine (no KV cache): at every imagined step
  the last `history` states and their blocks are re-run from scratch through
  the whole predictor (plain block-causal attention over the window) and the
  last step's prediction appended, `history` times the per-step work of the
  cached rollout;
- {"op": "train", "tokens": n}: the milliseconds of one training step on a
  random micro-batch: rollout, loss (MSE + cosine distance averaged over the
  steps), backward, torch.optim.AdamW (lr 1e-3, betas 0.9/0.999, eps 1e-8,
  weight decay 0.05) (the first request warms up with one step first).

Run by hand: `python bench/predictor_reference.py --models DIR --threads 1`,
then type requests.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors.torch import load_file
from torch import nn

ENCODING_BASE = 10_000.0


def sinusoidal(n, width):
    """Fixed sinusoidal encodings of positions 0..n, [n, width] (even sin, odd cos)."""
    positions = torch.arange(n, dtype=torch.float32).unsqueeze(1)
    pairs = (width + 1) // 2
    inv_freq = (torch.arange(pairs, dtype=torch.float32) * (-2.0 / width) * math.log(ENCODING_BASE)).exp()
    angles = positions * inv_freq.unsqueeze(0)
    return torch.stack([angles.sin(), angles.cos()], 2).reshape(n, 2 * pairs)[:, :width]


def rotate(x, cos, sin):
    half = x.shape[3] // 2
    x1, x2 = x[..., :half], x[..., half:]
    return torch.cat([x1 * cos - x2 * sin, x1 * sin + x2 * cos], 3)


class Block(nn.Module):
    def __init__(self, width, heads, mlp_ratio):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.norm2 = nn.LayerNorm(width)
        self.fc1 = nn.Linear(width, mlp_ratio * width)
        self.fc2 = nn.Linear(mlp_ratio * width, width)

    def forward(self, x, rotary, past=None, mask=None):
        b, s, w = x.shape
        qkv = self.qkv(self.norm1(x)).reshape(b, s, 3, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = rotate(qkv[0], *rotary), rotate(qkv[1], *rotary), qkv[2]
        keys, values = (k, v) if past is None else (torch.cat([past[0], k], 2), torch.cat([past[1], v], 2))
        attended = F.scaled_dot_product_attention(q, keys, values, attn_mask=mask)
        x = x + self.proj(attended.permute(0, 2, 1, 3).reshape(b, s, w))
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x)))), (k, v)


class Predictor(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.n, self.d, self.history = cfg["tokens_per_state"], cfg["latent_dim"], cfg["history"]
        w = cfg["width"]
        self.visual_in = nn.Linear(self.d, w)
        self.action_in = nn.Linear(cfg["action_dim"], w)
        self.blocks = nn.ModuleList(Block(w, cfg["heads"], cfg["mlp_ratio"]) for _ in range(cfg["depth"]))
        self.final_norm = nn.LayerNorm(w)
        self.head = nn.Linear(w, self.d)
        half = w // cfg["heads"] // 2
        self.register_buffer("spatial", sinusoidal(self.n, w), persistent=False)
        inv_freq = (torch.arange(half, dtype=torch.float32) * (-2.0 / (2 * half)) * math.log(ENCODING_BASE)).exp()
        self.register_buffer("inv_freq", inv_freq, persistent=False)
        self.masks = {}

    def embed(self, latents, actions):
        b, t = latents.shape[:2]
        visual = self.visual_in(latents) + self.spatial
        action = self.action_in(actions).unsqueeze(2)
        return torch.cat([visual, action], 2).reshape(b, t * (self.n + 1), -1)

    def readout(self, hidden, z):
        return z + self.head(self.final_norm(hidden[..., : self.n, :]))

    def rotary_steps(self, steps):
        angles = torch.arange(steps, dtype=torch.float32).unsqueeze(1) * self.inv_freq.unsqueeze(0)
        return angles.cos(), angles.sin()

    def rotary_tokens(self, table, first, steps):
        def pick(t):
            rows = t[first : first + steps]
            return rows if steps == 1 else rows.repeat_interleave(self.n + 1, 0)

        return pick(table[0]), pick(table[1])

    def mask(self, steps):
        if steps not in self.masks:
            step = torch.arange(steps).repeat_interleave(self.n + 1)
            lag = step.unsqueeze(1) - step.unsqueeze(0)
            self.masks[steps] = (lag >= 0) & (lag < self.history)
        return self.masks[steps]

    def rollout(self, history_latents, history_actions, candidates):
        b, k = candidates.shape[:2]
        h = history_latents.shape[1]
        keep = (self.history - 1) * (self.n + 1)
        table = self.rotary_steps(h + k)
        caches = [None] * len(self.blocks)
        if h > 1 and keep > 0:
            x = self.embed(history_latents[:, : h - 1], history_actions)
            rotary, mask = self.rotary_tokens(table, 0, h - 1), self.mask(h - 1)
            for i, block in enumerate(self.blocks):
                x, (keys, values) = block(x, rotary, None, mask)
                keys, values = keys[:, :, -keep:], values[:, :, -keep:]
                caches[i] = (keys.expand(b, -1, -1, -1), values.expand(b, -1, -1, -1))
        z = history_latents[:, h - 1].expand(b, self.n, self.d)
        predictions = []
        for step in range(k):
            x = self.embed(z.unsqueeze(1), candidates[:, step : step + 1])
            rotary = self.rotary_tokens(table, h - 1 + step, 1)
            for i, block in enumerate(self.blocks):
                x, (keys, values) = block(x, rotary, caches[i], None)
                if keep > 0:
                    if caches[i] is not None:
                        keys, values = torch.cat([caches[i][0], keys], 2), torch.cat([caches[i][1], values], 2)
                    caches[i] = (keys[:, :, -keep:], values[:, :, -keep:])
            z = self.readout(x, z)
            predictions.append(z)
        return torch.stack(predictions, 1)


    def forward_window(self, latents, actions):
        """z_{t+1} from one window of at most `history` steps, recomputed from scratch."""
        steps = latents.shape[1]
        x = self.embed(latents, actions)
        rotary, mask = self.rotary_tokens(self.rotary_steps(steps), 0, steps), self.mask(steps)
        for block in self.blocks:
            x = block(x, rotary, None, mask)[0]
        hidden = x.reshape(latents.shape[0], steps, self.n + 1, -1)
        return self.readout(hidden[:, -1], latents[:, -1])

    def rollout_rerun(self, history_latents, history_actions, candidates):
        """The uncached rollout of common research planners: every imagined step
        re-runs the last `history` states (and their blocks) from scratch."""
        b, k = candidates.shape[:2]
        h = history_latents.shape[1]
        states = list(history_latents.expand(b, -1, -1, -1).unbind(1))
        blocks = list(history_actions.expand(b, -1, -1).unbind(1))
        predictions = []
        for step in range(k):
            blocks.append(candidates[:, step])
            window = min(self.history, h + step)
            z = self.forward_window(torch.stack(states[-window:], 1), torch.stack(blocks[-window:], 1))
            states.append(z)
            predictions.append(z)
        return torch.stack(predictions, 1)


def load(folder):
    cfg = json.loads((folder / "config.json").read_text())
    model = Predictor(cfg)
    model.load_state_dict(load_file(folder / "model.safetensors"), strict=True)
    return model, cfg


def window_losses(predictions, targets):
    mse = (predictions - targets).square().mean((2, 3))
    cos = F.cosine_similarity(predictions.flatten(2, 3), targets.flatten(2, 3), 2, 1e-8)
    return (mse - cos + 1.0).mean(1)


def elapsed_ms(fn):
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1e3


def emit(**record):
    print(json.dumps(record), flush=True)


def check(model, folder, tokens):
    t = load_file(folder / "check.safetensors")
    with torch.no_grad():
        got = model.rollout(t["history_latents"], t["history_actions"], t["candidates"])
        rerun = model.rollout_rerun(t["history_latents"], t["history_actions"], t["candidates"])
    emit(
        kind="check",
        tokens=tokens,
        horizon=t["candidates"].shape[1],
        max_abs_diff=(got - t["expected"]).abs().max().item(),
        max_abs=t["expected"].abs().max().item(),
        # The re-running rollout's first step is the cached one's (later steps
        # differ by design: the window's oldest tokens lose their context).
        rerun_first_step_diff=(rerun[:, 0] - t["expected"][:, 0]).abs().max().item(),
    )


def decision_case(model, cfg, args, horizon, rerun=False):
    """One decision's inputs; returns a function running the decision (cached,
    or re-running the window when `rerun`), warmed up."""
    n, d, a, h = cfg["tokens_per_state"], cfg["latent_dim"], cfg["action_dim"], cfg["history"]
    history_latents = torch.randn(1, h, n, d)
    history_actions = torch.randn(1, h - 1, a)
    plans = torch.randn(args.candidates, horizon, a).clamp(-1, 1)

    def imagine():
        with torch.no_grad():
            rollout = model.rollout_rerun if rerun else model.rollout
            return rollout(history_latents, history_actions, plans).mean().item()

    imagine()
    return lambda: [imagine() for _ in range(args.iterations)]


def train_case(model, cfg, args):
    """A training step on a random micro-batch; returns it, warmed up."""
    n, d, a, h = cfg["tokens_per_state"], cfg["latent_dim"], cfg["action_dim"], cfg["history"]
    b, k = args.micro_batch, args.h_train
    history_latents = torch.randn(b, h, n, d)
    history_actions = torch.randn(b, h - 1, a)
    future_actions = torch.randn(b, k, a).clamp(-1, 1)
    targets = torch.randn(b, k, n, d)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.05)

    def step():
        opt.zero_grad()
        predicted = model.rollout(history_latents, history_actions, future_actions)
        window_losses(predicted, targets).mean().backward()
        opt.step()

    step()
    return step


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", type=Path, required=True, help="folder with tokens-<n>/ checkpoints")
    p.add_argument("--threads", type=int, required=True)
    p.add_argument("--candidates", type=int, default=100)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--micro-batch", type=int, default=16)
    p.add_argument("--h-train", type=int, default=5)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    emit(kind="torch", version=torch.__version__)
    models, cases = {}, {}
    for line in sys.stdin:
        request = json.loads(line)
        tokens = request["tokens"]
        folder = args.models / f"tokens-{tokens}"
        if tokens not in models:
            models[tokens] = load(folder)
        model, cfg = models[tokens]
        if request["op"] == "check":
            check(model, folder, tokens)
            continue
        key = (request["op"], tokens, request.get("horizon"))
        if key not in cases:
            if request["op"] in ("decision", "decision-rerun"):
                rerun = request["op"] == "decision-rerun"
                cases[key] = decision_case(model, cfg, args, request["horizon"], rerun)
            else:
                cases[key] = train_case(model, cfg, args)
        emit(kind="time", ms=elapsed_ms(cases[key]))


if __name__ == "__main__":
    main()
