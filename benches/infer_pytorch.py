#!/usr/bin/env python3
"""PyTorch baseline for `tinydt bench runtime`: the paper-size decision transformer (Hugging
Face transformers' DecisionTransformerModel), one action from a full context of K timesteps,
eval mode, no gradients, timed on one thread.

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
    args = ap.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    k = 20
    cfg = DecisionTransformerConfig(
        state_dim=17, act_dim=8, hidden_size=128, n_layer=3, n_head=1, n_inner=512,
        activation_function="relu", max_ep_len=1000, action_tanh=True, n_positions=1024,
    )
    model = DecisionTransformerModel(cfg).eval()
    states = torch.randn(1, k, 17)
    actions = torch.rand(1, k, 8) * 2 - 1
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
        "torch": torch.__version__, "transformers": transformers.__version__,
    }))


if __name__ == "__main__":
    main()
