"""Benchmark: cost of VisualBackProp saliency against the forward pass and input gradients.

``guardian-policy bench attention [--threads N] [--json PATH]``

For both presets at batch 1 and 64, side by side in one run: forward alone, forward + VBP
(the policy's own pass), forward + input-gradient saliency (a backward pass). Targets: VBP
adds at most 30% to the forward pass, and what it adds is at least 3x less than what
gradient saliency adds (``grad_over_vbp_added``; ``grad_over_vbp_total`` compares the
whole passes, forward included).
Also the step cost of the CfC head against the LSTM head.
"""

from __future__ import annotations

import argparse

import torch

from guardian_policy.attention.visual_backprop import gradient_saliency
from guardian_policy.bench.timing import format_table, time_calls
from guardian_policy.policies import GuardianConfig, GuardianPolicy
from guardian_policy.utils.files import write_json

SHAPES = {"canyon": ((3, 19, 33), 2), "drone": ((3, 144, 256), 4)}


def _policy(preset: str, head: str, saliency: bool) -> GuardianPolicy:
    shape, adim = SHAPES[preset]
    cfg = GuardianConfig(preset=preset, image_shape=shape, head=head, action_dim=adim,
                         action_low=[-1.0] * adim, action_high=[1.0] * adim)
    torch.manual_seed(0)
    return GuardianPolicy(cfg, write_saliency=saliency).eval()


def bench_preset(preset: str, batch: int, repeats: int) -> dict:
    shape, _ = SHAPES[preset]
    plain = _policy(preset, "cfc", saliency=False)
    with_vbp = _policy(preset, "cfc", saliency=True)
    lstm = _policy(preset, "lstm", saliency=False)
    obs = torch.rand(batch, 1, *shape)

    def forward():
        with torch.no_grad():
            plain.run(obs)

    def forward_vbp():
        with torch.no_grad():
            with_vbp.run(obs)

    def forward_grad():
        x = obs.clone().requires_grad_(True)
        action, _, _ = plain.run(x)
        gradient_saliency(action, x)

    def forward_lstm():
        with torch.no_grad():
            lstm.run(obs)

    feats = torch.randn(batch, plain.backbone.output_size)
    cfc_state, lstm_state = plain.initial_state(batch), lstm.initial_state(batch)
    dt = torch.full((batch, 1), plain.config.dt)

    def step_cfc():
        with torch.no_grad():
            plain.core.step(feats, cfc_state, dt)

    def step_lstm():
        with torch.no_grad():
            lstm.core.step(feats, lstm_state, dt)

    t = time_calls({"forward": forward, "forward+vbp": forward_vbp, "forward+grad": forward_grad,
                    "forward_lstm": forward_lstm, "cfc_step": step_cfc, "lstm_step": step_lstm},
                   repeats=repeats)
    return {
        "preset": preset,
        "batch": batch,
        "forward_ms": 1e3 * t["forward"],
        "forward_vbp_ms": 1e3 * t["forward+vbp"],
        "forward_grad_ms": 1e3 * t["forward+grad"],
        "vbp_overhead": t["forward+vbp"] / t["forward"] - 1.0,
        # what each saliency adds on top of the forward pass that both need for the action
        "grad_over_vbp_added": (t["forward+grad"] - t["forward"])
        / max(t["forward+vbp"] - t["forward"], 1e-9),
        "grad_over_vbp_total": t["forward+grad"] / t["forward+vbp"],
        "forward_lstm_ms": 1e3 * t["forward_lstm"],
        "cfc_step_ms": 1e3 * t["cfc_step"],
        "lstm_step_ms": 1e3 * t["lstm_step"],
        "cfc_over_lstm_step": t["cfc_step"] / t["lstm_step"],
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="guardian-policy bench attention", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved repeats (default 7)")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64], help="batch sizes")
    parser.add_argument("--presets", nargs="+", default=list(SHAPES), choices=list(SHAPES))
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = [bench_preset(p, b, args.repeats) for p in args.presets for b in args.batches]
    cols = ["preset", "batch", "forward_ms", "forward_vbp_ms", "forward_grad_ms", "vbp_overhead",
            "grad_over_vbp_added", "grad_over_vbp_total", "forward_lstm_ms", "cfc_step_ms", "lstm_step_ms", "cfc_over_lstm_step"]
    shown = [{k: (f"{v:.3f}" if isinstance(v, float) else v) for k, v in r.items()} for r in rows]
    print(format_table(shown, cols))
    ok_vbp = all(r["vbp_overhead"] <= 0.30 for r in rows)
    ok_grad = all(r["grad_over_vbp_added"] >= 3.0 for r in rows)
    print(f"\ntargets: VBP overhead <= 30%: {'met' if ok_vbp else 'NOT met'}; "
          f"gradient saliency's added cost >= 3x VBP's: {'met' if ok_grad else 'NOT met'}")
    result = {"rows": rows, "threads": args.threads, "targets": {"vbp_overhead": ok_vbp, "grad_over_vbp": ok_grad}}
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
