"""The whole control step of the shared-autonomy policy, batch 1, one thread.

``guardian-policy bench step [--repeats N]``

One call of :class:`~guardian_policy.coop.SharedAutonomyPolicy` is what a live control loop
runs every period: the guardian's forward pass with its VisualBackProp saliency and center,
the pilot's gaze as attention, the intervention switch, and the cooperative QP. It is timed
mid-flight (the recurrent and switch states carried from the previous call, as a control
loop carries them) beside the guardian's forward pass alone (the same weights, no saliency,
called on the same keys), for each preset:

=======  ==============================================  =====================  ==========
preset   guardian                                        image                  target
=======  ==============================================  =====================  ==========
canyon   the shipped ``canyon_cfc``                      3 x 19 x 33 ray image  <= 2 ms
drone    the drone preset, seeded random weights         3 x 144 x 256 camera   <= 5 ms
forest   the shipped ``forest_cfc``                      3 x 72 x 128 camera    <= 5 ms
=======  ==============================================  =====================  ==========

The QPs are model-free (:func:`~guardian_policy.coop.default_qp`, horizon 10), with the
canyon's 2 stick axes and the drone's 4 velocity commands. ``forest`` is what the
ForestTarget experiment flies (its camera at 72 x 128); ``drone`` is the preset's own
resolution, the drone's budget.
"""

from __future__ import annotations

import argparse
from typing import Any

import torch
from gymnasium.spaces import Box
from tensordict import TensorDict

from guardian_policy.bench.timing import format_table, time_calls
from guardian_policy.coop import (
    GazeAttention,
    InterventionSwitch,
    SharedAutonomyPolicy,
    SwitchConfig,
    default_qp,
)
from guardian_policy.keys import (
    ENV_STATE_KEY,
    IS_INIT_KEY,
    OBSERVATION_KEY,
    PILOT_ACTION_KEY,
    PILOT_GAZE_KEY,
)
from guardian_policy.policies import GuardianConfig, GuardianPolicy

TARGETS_MS = {"canyon": 2.0, "drone": 5.0, "forest": 5.0}
_SHIPPED = {"canyon": "canyon_cfc", "forest": "forest_cfc"}


def _guardian(preset: str) -> GuardianPolicy:
    if preset in _SHIPPED:
        return GuardianPolicy.from_pretrained(_SHIPPED[preset]).eval()
    torch.manual_seed(0)
    cfg = GuardianConfig(preset="drone", image_shape=(3, 144, 256), action_dim=4,
                         action_low=[-1.0] * 4, action_high=[1.0] * 4)
    return GuardianPolicy(cfg).eval()


def _step_fns(preset: str) -> dict[str, Any]:
    """``{"forward": ..., "control step": ...}`` of ``preset``, each one call at batch 1."""
    guardian = _guardian(preset)
    cfg = guardian.config
    m = cfg.action_dim
    policy = SharedAutonomyPolicy(guardian, GazeAttention(), InterventionSwitch(SwitchConfig(d_f=0.2, dt=cfg.dt)),
                                  default_qp(Box(-1.0, 1.0, (m,))))
    plain = type(guardian)(cfg, write_saliency=False).eval()  # the same weights, no saliency
    plain.load_state_dict(guardian.state_dict())
    obs = {OBSERVATION_KEY: torch.rand(1, *cfg.image_shape)}
    if cfg.state_indices:  # the instruments the canyon guardian reads
        obs[ENV_STATE_KEY] = torch.zeros(1, max(cfg.state_indices) + 1)
    td = TensorDict({**obs, PILOT_ACTION_KEY: torch.zeros(1, m), PILOT_GAZE_KEY: torch.tensor([[0.5, 0.5, 1.0]]),
                     IS_INIT_KEY: torch.ones(1, 1, dtype=torch.bool)}, [1])
    with torch.no_grad():
        carried = policy.carry_over(policy(td.clone()))  # mid-flight: the states of a first step
    inputs = td.exclude(IS_INIT_KEY).update(carried)
    alone = TensorDict(obs, [1]).update(carried.select(*plain.in_keys, strict=False))

    @torch.no_grad()
    def forward() -> None:
        plain(alone.clone())

    @torch.no_grad()
    def control_step() -> None:
        policy(inputs.clone())

    return {"forward": forward, "control step": control_step}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Time the control step of each preset; print the table; return the figures (ms)."""
    ap = argparse.ArgumentParser(prog="guardian-policy bench step", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7, help="interleaved repeats (default 7)")
    ap.add_argument("--presets", nargs="+", choices=sorted(TARGETS_MS), default=sorted(TARGETS_MS))
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    fns = {f"{p} {name}": fn for p in args.presets for name, fn in _step_fns(p).items()}
    t = time_calls(fns, repeats=args.repeats)
    out = {p: {"forward_ms": 1e3 * t[f"{p} forward"], "control_step_ms": 1e3 * t[f"{p} control step"],
               "target_ms": TARGETS_MS[p]} for p in args.presets}
    rows = [{"preset": p, "forward_ms": f"{r['forward_ms']:.3f}", "control_step_ms": f"{r['control_step_ms']:.3f}",
             "target_ms": f"{r['target_ms']:g}", "met": "yes" if r["control_step_ms"] <= r["target_ms"] else "NO"}
            for p, r in out.items()]
    print("Control step of SharedAutonomyPolicy (forward + VBP + center + switch + QP), batch 1, 1 thread")
    print(format_table(rows, ["preset", "forward_ms", "control_step_ms", "target_ms", "met"]))
    return out


if __name__ == "__main__":
    main()
