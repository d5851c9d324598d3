#!/usr/bin/env python3
"""Checks tinydt checkpoints against Hugging Face transformers' DecisionTransformerModel,
both ways:

1. a checkpoint written by `tinydt train` loads into DecisionTransformerModel with
   load_state_dict(strict=True) and gives the action `tinydt predict` gives;
2. a DecisionTransformerModel saved by transformers (save_pretrained) loads in
   `tinydt predict` and gives the action transformers gives.

    python3 tests/hf/crosscheck.py --tinydt target/release/tinydt --model runs/x/dt.safetensors

Needs torch, transformers and safetensors. Prints one JSON object with the largest
differences and exits 1 if either exceeds --tolerance.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import torch
from safetensors import safe_open
from safetensors.torch import load_file
from transformers import DecisionTransformerConfig, DecisionTransformerModel


def context(cfg, n, seed):
    g = torch.Generator().manual_seed(seed)
    states = (torch.randn(n, cfg.state_dim, generator=g) * 0.5).tolist()
    actions = (torch.rand(n, cfg.act_dim, generator=g) - 0.5).tolist()
    rtg = [300.0 - 0.3 * i for i in range(n)]
    timesteps = list(range(100, 100 + n))
    return {"states": states, "actions": actions, "returns_to_go": rtg, "timesteps": timesteps}


def hf_action(model, ctx, norm):
    sd, ad = model.config.state_dim, model.config.act_dim
    n = len(ctx["states"])
    s = torch.tensor(ctx["states"])
    a = torch.tensor(ctx["actions"])
    if norm is not None:
        s = (s - torch.tensor(norm["state_mean"])) / torch.tensor(norm["state_std"])
        a = (a - torch.tensor(norm["action_offset"])) / torch.tensor(norm["action_scale"])
        r = torch.tensor(ctx["returns_to_go"]) / norm["return_scale"]
    else:
        r = torch.tensor(ctx["returns_to_go"])
    a[-1] = 0.0  # the current action is not known yet (it cannot reach the state token)
    with torch.no_grad():
        _, pred, _ = model(
            states=s.reshape(1, n, sd), actions=a.reshape(1, n, ad), rewards=None,
            returns_to_go=r.reshape(1, n, 1), timesteps=torch.tensor(ctx["timesteps"]).reshape(1, n),
            attention_mask=torch.ones(1, n), return_dict=False,
        )
    y = pred[0, -1]
    if norm is not None:
        y = torch.tensor(norm["action_offset"]) + torch.tensor(norm["action_scale"]) * y
    return y.tolist()


def tinydt_action(binary, model_path, ctx_path):
    out = subprocess.run([binary, "predict", "--model", model_path, "--context", ctx_path, "--json"],
                         capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"tinydt predict failed on {model_path}: {out.stderr.strip()}")
    return json.loads(out.stdout)["action"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tinydt", required=True, help="the tinydt binary")
    ap.add_argument("--model", required=True, help="a checkpoint from tinydt train")
    ap.add_argument("--tolerance", type=float, default=1e-4)
    args = ap.parse_args()
    cfg_path = os.path.join(os.path.dirname(os.path.abspath(args.model)), "config.json")
    cfg = DecisionTransformerConfig.from_json_file(cfg_path)
    report = {"transformers": __import__("transformers").__version__, "torch": torch.__version__}

    # 1. ours → transformers.
    model = DecisionTransformerModel(cfg)
    missing, unexpected = model.load_state_dict(load_file(args.model), strict=True)
    model.eval()
    with safe_open(args.model, "pt") as f:
        norm = json.loads(f.metadata()["tinydt"])["normalization"]
    with tempfile.TemporaryDirectory() as tmp:
        with open(cfg_path) as f:
            k = json.load(f).get("max_length", 20)  # K (transformers 5 keeps it out of the config)
        ctx = context(cfg, k, 1)
        ctx_path = os.path.join(tmp, "context.json")
        with open(ctx_path, "w") as f:
            json.dump(ctx, f)
        ours = tinydt_action(args.tinydt, args.model, ctx_path)
        theirs = hf_action(model, ctx, norm)
        report["ours_in_transformers_max_abs_diff"] = max(abs(x - y) for x, y in zip(ours, theirs))

        # 2. transformers → ours (random weights, identity normalisation).
        torch.manual_seed(3)
        hf = DecisionTransformerModel(cfg)
        with torch.no_grad():
            for p in hf.parameters():
                p.add_(torch.randn_like(p) * 0.05)
            hf.encoder.wpe.weight.zero_()  # the decision transformer has no positional embedding
        hf.eval()
        save_dir = os.path.join(tmp, "hf")
        hf.save_pretrained(save_dir)
        ours = tinydt_action(args.tinydt, os.path.join(save_dir, "model.safetensors"), ctx_path)
        theirs = hf_action(hf, ctx, None)
        report["transformers_in_ours_max_abs_diff"] = max(abs(x - y) for x, y in zip(ours, theirs))
    print(json.dumps(report))
    worst = max(report["ours_in_transformers_max_abs_diff"], report["transformers_in_ours_max_abs_diff"])
    sys.exit(0 if worst <= args.tolerance else 1)


if __name__ == "__main__":
    main()
