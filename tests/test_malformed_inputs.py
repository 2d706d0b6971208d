"""Every malformed input to a public entry point is a clear error, never a raw one.

One row per input, as a hostile user would try them: the call, and the word the error
must name (the argument or field). A clear error is a ``ValueError``, ``TypeError`` or
``FileNotFoundError`` whose message names it; anything else (a raw torch / numpy / JSBSim
error, an ``AttributeError``, a hang, or no error at all) fails the row. Inputs the control
loop meets while flying (a pilot's command, the guardian's own output) get a takeover
instead, specified in ``tests/test_shared_autonomy.py``.
"""

from __future__ import annotations

import math
import signal
from collections.abc import Callable

import numpy as np
import pytest
import torch
from tensordict import TensorDict

CLEAR = (ValueError, TypeError, FileNotFoundError)


def _guardian_config(**kw):
    from guardian_policy.policies import GuardianConfig

    return GuardianConfig(**kw)


def _forward(**entries):
    from guardian_policy.policies import GuardianConfig, GuardianPolicy

    policy = GuardianPolicy(GuardianConfig())
    batch = entries.pop("batch", [2])
    td = TensorDict({"observation": torch.rand(*batch, 3, 19, 33), **entries}, batch)
    return policy(td)


def _switch_config(**kw):
    from guardian_policy.coop import SwitchConfig

    return SwitchConfig(**kw)


def _switch_step(pilot, guardian, valid):
    from guardian_policy.coop import InterventionSwitch, SwitchConfig

    return InterventionSwitch(SwitchConfig(d_f=0.2)).step(pilot, guardian, valid)


def _qp(**kw):
    from guardian_policy.coop import CooperativeQP

    args = {"horizon": 5, "Q_h": torch.ones(2), "Q_G": 50 * torch.ones(2),
            "u_min": -torch.ones(2), "u_max": torch.ones(2), **kw}
    return CooperativeQP(**args)


def _qp_call(u_R, u_G, I):  # noqa: E741  (the paper's symbol)
    return _qp()(u_R, u_G, I)


def _canyon(**kw):
    import gymnasium as gym

    import guardian_policy.envs  # noqa: F401

    return gym.make("guardian_policy/CanyonRun-v0", **kw)


def _canyon_reset(options):
    env = _canyon(flight_distance=600.0)
    try:
        return env.reset(seed=0, options=options)
    finally:
        env.close()


def _forest(resolution=(36, 64), **kw):
    import gymnasium as gym

    import guardian_policy.envs  # noqa: F401

    return gym.make("guardian_policy/ForestTarget-v0", resolution=resolution, **kw)


def _forest_reset(options):
    env = _forest()
    try:
        return env.reset(seed=0, options=options)
    finally:
        env.close()


def _pilot(name, **kw):
    from guardian_policy.pilots import make_pilot

    env = _canyon(flight_distance=600.0)
    try:
        return make_pilot(name, env, **kw)
    finally:
        env.close()


def _from_pretrained(name, **kw):
    from guardian_policy.policies import GuardianPolicy

    return GuardianPolicy.from_pretrained(name, **kw)


def _train_config(*argv):
    from guardian_policy.training.train import parse_config

    return parse_config([*argv, "--progress=false"])


def _record_config(*argv):
    from guardian_policy.recording.record import parse_config

    return parse_config(list(argv))


def _experiment_config(*argv):
    from guardian_policy.experiment.config import ExperimentConfig
    from guardian_policy.utils.recipes import parse_recipe

    return parse_recipe(ExperimentConfig, list(argv), flags=("tune_only",))


def _gaze_map(*args, **kw):
    from guardian_policy.attention import gaze_to_map

    return gaze_to_map(*args, **kw)


def _center(maps):
    from guardian_policy.attention import attention_center

    return attention_center(maps)


def _evaluate(policy, seeds, **kw):
    from guardian_policy.training.evaluation import evaluate_policy

    return evaluate_policy(policy, seeds, **kw)


NAN = math.nan
ROWS: list[tuple[str, Callable[[], object], str]] = [
    # the network's configuration and inputs
    ("config hidden_size as text", lambda: _guardian_config(hidden_size="32"), "hidden_size"),
    ("config hidden_size 0", lambda: _guardian_config(hidden_size=0), "hidden_size"),
    ("config unknown head", lambda: _guardian_config(head="gru"), "head"),
    ("config 2-d image_shape", lambda: _guardian_config(image_shape=(3, 19)), "image_shape"),
    ("config fps NaN", lambda: _guardian_config(fps=NAN), "fps"),
    ("config fps 0", lambda: _guardian_config(fps=0.0), "fps"),
    ("config action_low above action_high", lambda: _guardian_config(action_low=(1.0, 1.0), action_high=(-1.0, -1.0)), "action_low"),
    ("config action_low NaN", lambda: _guardian_config(action_low=(NAN, -1.0)), "action_low"),
    ("observation without channels", lambda: _forward(observation=torch.rand(2, 19, 33)), "observation"),
    ("observation of 4 channels", lambda: _forward(observation=torch.rand(2, 4, 19, 33)), "observation"),
    ("observation of another size", lambda: _forward(observation=torch.rand(2, 3, 20, 33)), "observation"),
    ("observation as integers", lambda: _forward(observation=torch.randint(0, 255, (2, 3, 19, 33))), "observation"),
    ("recurrent state of another size", lambda: _forward(recurrent_state=torch.zeros(2, 7)), "recurrent_state"),
    ("recurrent state NaN", lambda: _forward(recurrent_state=torch.full((2, 32), NAN)), "recurrent_state"),
    ("is_init as floats of another shape", lambda: _forward(is_init=torch.zeros(2, 3)), "is_init"),
    # loading
    ("unknown shipped name", lambda: _from_pretrained("canyon_cfx"), "canyon_cfx"),
    ("name escaping the folder", lambda: _from_pretrained("../pretrained/canyon_cfc"), "../pretrained"),
    ("folder that is no saved policy", lambda: _from_pretrained("/tmp"), "/tmp"),
    ("revision for a shipped name", lambda: _from_pretrained("canyon_cfc", revision="main"), "revision"),
    # the switch and the cooperative QP
    ("d_f as text", lambda: _switch_config(d_f="0.4"), "d_f"),
    ("d_f negative", lambda: _switch_config(d_f=-0.1), "d_f"),
    ("d_f NaN", lambda: _switch_config(d_f=NAN), "d_f"),
    ("max_stale_s infinite", lambda: _switch_config(max_stale_s=math.inf), "max_stale_s"),
    ("dt 0", lambda: _switch_config(dt=0.0), "dt"),
    ("unknown stale rule", lambda: _switch_config(stale="wait"), "stale"),
    ("unknown switch mode", lambda: _switch_config(mode="fuzzy"), "mode"),
    ("switch centers of another width", lambda: _switch_step(torch.rand(2, 3), torch.rand(2, 2), torch.ones(2, dtype=torch.bool)), "center"),
    ("switch batches that differ", lambda: _switch_step(torch.rand(3, 2), torch.rand(2, 2), torch.ones(2, dtype=torch.bool)), "center"),
    ("QP horizon 0", lambda: _qp(horizon=0), "horizon"),
    ("QP negative pilot weight", lambda: _qp(Q_h=-torch.ones(2)), "Q_h"),
    ("QP box inverted", lambda: _qp(u_min=torch.ones(2), u_max=-torch.ones(2)), "u_min"),
    ("QP weights of another size", lambda: _qp(Q_G=torch.ones(3)), "Q_G"),
    ("QP pilot command of another size", lambda: _qp_call(torch.zeros(1, 3), torch.zeros(1, 2), torch.ones(1)), "u_pilot"),
    ("QP intervention outside [0, 1]", lambda: _qp_call(torch.zeros(1, 2), torch.zeros(1, 2), torch.full((1,), 2.0)), "I"),
    # environments
    ("CanyonRun unknown mode", lambda: _canyon(mode="night"), "mode"),
    ("CanyonRun unknown aircraft", lambda: _canyon(aircraft="b747"), "aircraft"),
    ("CanyonRun control rate 0", lambda: _canyon(control_rate=0.0), "control_rate"),
    ("CanyonRun flight distance 0", lambda: _canyon(flight_distance=0.0), "flight_distance"),
    ("CanyonRun flight distance NaN", lambda: _canyon(flight_distance=NAN), "flight_distance"),
    ("CanyonRun 0 rows", lambda: _canyon(rows=0), "rows"),
    ("CanyonRun field of view 0", lambda: _canyon(fov_deg=(0.0, 60.0)), "fov_deg"),
    ("CanyonRun max_steps 0", lambda: _canyon(max_steps=0), "max_steps"),
    ("CanyonRun unknown reset option", lambda: _canyon_reset({"wind": 3}), "wind"),
    ("ForestTarget resolution 0", lambda: _forest(resolution=(0, 0)), "resolution"),
    ("ForestTarget unknown start", lambda: _forest_reset({"start": 9}), "start"),
    ("ForestTarget unknown season", lambda: _forest_reset({"season": "monsoon"}), "season"),
    # pilots
    ("unknown pilot", lambda: _pilot("ghost"), "ghost"),
    ("noisy pilot probability 2", lambda: _pilot("noisy", probability=2.0), "probability"),
    ("profiles file missing", lambda: _pilot("novice", profiles_file="/nonexistent/profiles.yaml"), "profiles"),
    # attention functions
    ("gaze map of negative size", lambda: _gaze_map(torch.tensor([0.5, 0.5]), (-1, 33)), "size"),
    ("attention center of a 1-d map", lambda: _center(torch.rand(19)), "maps"),
    ("attention center of a negative map", lambda: _center(-torch.ones(19, 33)), "maps"),
    # recipes and commands
    ("train: unknown field", lambda: _train_config("--optim.learning_rate=1"), "learning_rate"),
    ("train: negative lr", lambda: _train_config("--optim.lr=-1"), "lr"),
    ("train: batch size 0", lambda: _train_config("--batch_size=0"), "batch_size"),
    ("train: burn-in past the window", lambda: _train_config("--data.seq_len=8", "--data.burn_in=8"), "burn_in"),
    ("train: missing recipe", lambda: _train_config("recipes/nonexistent.yaml"), "nonexistent"),
    ("record: unknown field", lambda: _record_config("--episodez=3"), "episodez"),
    ("record: 0 episodes", lambda: _record_config("--episodes=0"), "episodes"),
    ("experiment: 0 rounds", lambda: _experiment_config("--rounds=0"), "rounds"),
    ("experiment: unknown condition", lambda: _experiment_config("--conditions=[pilot_alone,mind_reading]"), "mind_reading"),
    ("experiment: unknown profile", lambda: _experiment_config("--profiles=[ace]"), "ace"),
    ("evaluate: no seeds", lambda: _evaluate(object(), []), "seeds"),
]


class _Hang(Exception):
    pass


def _alarm(signum, frame):
    raise _Hang


@pytest.mark.parametrize("call, names", [pytest.param(c, n, id=i) for i, c, n in ROWS])
def test_malformed_input_is_a_clear_error(call: Callable[[], object], names: str) -> None:
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(60)
    try:
        with pytest.raises(CLEAR) as err:
            result = call()
            close = getattr(result, "close", None)
            if callable(close):
                close()
    except _Hang:
        pytest.fail("hangs (no answer within 60 s)")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert names.lower() in str(err.value).lower(), f"the error does not name {names!r}: {err.value}"


def test_the_table_is_a_sweep_not_a_sample() -> None:
    """Every public layer is probed (so a new entry point without rows stands out)."""
    kinds = {i.split(" ")[0].rstrip(":") for i, _, _ in ROWS}
    assert {"config", "observation", "QP", "CanyonRun", "ForestTarget", "train", "record",
            "experiment"} <= kinds
    assert len(ROWS) >= 60
    assert np.unique([i for i, _, _ in ROWS]).size == len(ROWS)
