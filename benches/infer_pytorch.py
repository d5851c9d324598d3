#!/usr/bin/env python3
"""PyTorch baseline for `tinydt bench runtime`: a decision transformer (Hugging Face
transformers' DecisionTransformerModel, random weights; the paper's shape unless told),
one action from a full context of K timesteps, eval mode, no gradients, timed on one thread.

    python3 benches/infer_pytorch.py --iterations 350 --threads 1

Prints one JSON object: us_per_action (the median of 7 runs), and the versions used.
Needs torch and transformers (pip install torch transformers).
"""
import argparse
import json
import statistics
import time

import torch
from transformers import DecisionTransformerConfig, DecisionTransformerModel


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=350)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--state-dim", type=int, default=17)
    ap.add_argument("--act-dim", type=int, default=8)
    ap.add_argument("--context", type=int, default=20)
    ap.add_argument("--hidden", type=int, default=128)
    ap.add_argument("--layers", type=int, default=3)
    ap.add_argument("--heads", type=int, default=1)
    ap.add_argument("--mlp", type=int, default=512)
    ap.add_argument("--activation", default="relu")
    ap.add_argument("--max-ep-len", type=int, default=1000)
    args = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    k = args.context
    cfg = DecisionTransformerConfig(
        state_dim=args.state_dim, act_dim=args.act_dim, hidden_size=args.hidden,
        n_layer=args.layers, n_head=args.heads, n_inner=args.mlp,
        activation_function=args.activation, max_ep_len=args.max_ep_len, action_tanh=True,
        n_positions=1024,
    )
    model = DecisionTransformerModel(cfg).eval()
    states = torch.randn(1, k, args.state_dim)
    actions = torch.rand(1, k, args.act_dim) * 2 - 1
    rtg = torch.rand(1, k, 1)
    timesteps = torch.arange(k).unsqueeze(0)
    mask = torch.ones(1, k)

    def act():
        _, action_preds, _ = model(
            states=states, actions=actions, rewards=None, returns_to_go=rtg,
            timesteps=timesteps, attention_mask=mask, return_dict=False,
        )
        return action_preds[0, -1]

    per_run = max(args.iterations // 7, 1)
    runs = []
    with torch.inference_mode():
        for _ in range(min(per_run, 20)):
            act()
        for _ in range(7):
            t0 = time.perf_counter()
            for _ in range(per_run):
                act()
            runs.append((time.perf_counter() - t0) * 1e6 / per_run)
    import transformers
    print(json.dumps({
        "us_per_action": statistics.median(runs), "runs": runs, "threads": args.threads,
        "context": k, "hidden": args.hidden, "layers": args.layers,
        "torch": torch.__version__, "transformers": transformers.__version__,
    }))


if __name__ == "__main__":
    main()
