#!/usr/bin/env python3
"""PyTorch baseline for `tinydt bench train`: the same decision transformer (Hugging Face
transformers' DecisionTransformerModel with the paper's config), the same batch, loss and
optimizer, timed on the CPU.

    python3 benches/train_pytorch.py --preset paper --batch-size 64 --steps 30 --threads 2

Prints one JSON object: steps_per_s, tokens_per_s, seconds, and the versions used.
Needs torch and transformers (pip install torch transformers).
"""
import argparse
import json
import time

import torch
from transformers import DecisionTransformerConfig, DecisionTransformerModel

PRESETS = {
    # K, hidden, layers, heads, mlp
    "paper": (20, 128, 3, 1, 512),
    "quick": (10, 64, 2, 2, 256),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    k, h, layers, heads, mlp = PRESETS[args.preset]
    cfg = DecisionTransformerConfig(
        state_dim=17, act_dim=8, hidden_size=h, n_layer=layers, n_head=heads, n_inner=mlp,
        activation_function="relu", resid_pdrop=0.1, embd_pdrop=0.1, attn_pdrop=0.1,
        max_ep_len=1000, action_tanh=True, n_positions=1024,
    )
    model = DecisionTransformerModel(cfg)
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    b = args.batch_size
    states = torch.randn(b, k, 17)
    actions = torch.rand(b, k, 8) * 2 - 1
    rtg = torch.rand(b, k, 1)
    timesteps = torch.randint(0, 1000 - k, (b, 1)) + torch.arange(k)
    mask = torch.ones(b, k)
    mask[: b // 4, : k // 2] = 0

    def step():
        _, action_preds, _ = model(
            states=states, actions=actions, rewards=None, returns_to_go=rtg,
            timesteps=timesteps, attention_mask=mask, return_dict=False,
        )
        m = mask.unsqueeze(-1)
        loss = (((action_preds - actions) ** 2) * m).sum() / (m.sum() * 8)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.25)
        opt.step()

    for _ in range(args.warmup):
        step()
    t0 = time.perf_counter()
    for _ in range(args.steps):
        step()
    dt = time.perf_counter() - t0
    import transformers
    print(json.dumps({
        "preset": args.preset, "batch_size": b, "steps": args.steps, "seconds": dt,
        "steps_per_s": args.steps / dt, "tokens_per_s": args.steps * b * 3 * k / dt,
        "threads": args.threads, "torch": torch.__version__,
        "transformers": transformers.__version__,
    }))


if __name__ == "__main__":
    main()
