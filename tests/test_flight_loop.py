"""The flight loop every flight goes through (:mod:`guardian_policy.pilots.flight`).

Checked against a loop written out here (gymnasium's reset/step by hand): the lockstep
batch flies each env exactly as it flies alone, ends flights where the env or
``max_steps`` ends them, hands ``on_step`` each transition in order, and stops on request
with the flights so far.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from guardian_policy.pilots.flight import FlightStopped, episode_record, fly, fly_lockstep
from guardian_policy.recording.toy import TOY_ID, ToyPilot


def _toy(max_steps: int = 40) -> gym.Env:
    return gym.make(TOY_ID, max_steps=max_steps)


def _by_hand(pilot: ToyPilot, env: gym.Env, seed: int, max_steps: int | None = None) -> dict:
    """The reference: reset, then act and step until the env (or the cap) ends it."""
    obs, info = env.reset(seed=seed)
    pilot.reset(seed)
    reward, steps, done, actions = 0.0, 0, False, []
    while not done:
        a = np.asarray(pilot.act(obs, info), np.float32)
        actions.append(a)
        obs, r, term, trunc, info = env.step(a)
        reward += float(r)
        steps += 1
        done = term or trunc or (max_steps is not None and steps >= max_steps)
    return {"reward": reward, "steps": steps, "crash": bool(info["crash"]), "actions": np.array(actions),
            "last_state": obs["state"]}


class _Pilots:
    """N toy pilots as one controller; logs which flights were asked at each step."""

    def __init__(self, n: int, gain: float = 2.0) -> None:
        self.pilots = [ToyPilot(gain=gain) for _ in range(n)]
        self.asked: list[list[int]] = []

    def reset(self, seeds) -> None:
        for p, s in zip(self.pilots, seeds, strict=True):
            p.reset(int(s))

    def act(self, observations, infos, active):
        self.asked.append([int(i) for i in np.flatnonzero(active)])
        out = np.zeros((len(self.pilots), 2), np.float32)
        for i in np.flatnonzero(active):
            out[i] = self.pilots[i].act(observations[i], infos[i])
        return out


def test_a_lockstep_batch_flies_each_env_as_it_flies_alone():
    # a negative gain steers away from the centre line: each flight crashes at a step its
    # start decides, and the batch must keep flying the rest after one has ended
    seeds = [0, 1, 2, 3, 4, 5]
    envs = [_toy() for _ in seeds]
    ctrl = _Pilots(len(seeds), gain=-3.0)
    steps_seen: dict[int, list[int]] = {i: [] for i in range(len(seeds))}
    flights = fly_lockstep(ctrl, envs, seeds, on_step=lambda i, t: steps_seen[i].append(t.step))
    ref_env = _toy()
    lengths = []
    for i, (seed, flight) in enumerate(zip(seeds, flights, strict=True)):
        ref = _by_hand(ToyPilot(gain=-3.0), ref_env, seed)
        assert (flight.seed, flight.steps, bool(flight.info["crash"])) == (seed, ref["steps"], ref["crash"])
        assert flight.reward == ref["reward"]
        assert flight.done
        assert steps_seen[i] == list(range(ref["steps"]))
        lengths.append(ref["steps"])
    assert len(set(lengths)) > 1, "the seeds must end at different steps for this test to mean anything"
    # an ended flight is never asked again
    for k, asked in enumerate(ctrl.asked):
        assert asked == [i for i, n in enumerate(lengths) if n > k]


def test_on_step_sees_each_transition_chained_to_the_next():
    env = _toy(max_steps=12)
    seen = []
    record, _ = fly(ToyPilot(), env, 7, on_step=seen.append)
    assert [t.step for t in seen] == list(range(record["steps"]))
    for a, b in zip(seen, seen[1:], strict=False):
        assert b.observation is a.next_observation and b.info is a.next_info
        assert not (a.terminated or a.truncated)
    assert seen[-1].terminated or seen[-1].truncated
    assert sum(t.reward for t in seen) == pytest.approx(record["reward"], abs=0)
    ref = _by_hand(ToyPilot(), _toy(max_steps=12), 7)
    np.testing.assert_array_equal(np.array([t.action for t in seen]), ref["actions"])


def test_max_steps_ends_a_flight_the_env_would_go_on_with():
    record, trace = fly(ToyPilot(), _toy(max_steps=40), 3, max_steps=9, trace=True)
    ref = _by_hand(ToyPilot(), _toy(max_steps=40), 3, max_steps=9)
    assert record["steps"] == ref["steps"] == 9
    assert record["reward"] == ref["reward"]
    assert trace["action"].shape == (9, 2)


def test_should_stop_raises_with_the_flights_so_far():
    asked = [0]

    def stop() -> bool:
        asked[0] += 1
        return asked[0] > 5  # five steps, then stop before the sixth

    envs = [_toy(), _toy()]
    with pytest.raises(FlightStopped) as stopped:
        fly_lockstep(_Pilots(2), envs, [0, 1], should_stop=stop)
    assert [f.steps for f in stopped.value.flights] == [5, 5]
    assert not any(f.done for f in stopped.value.flights)


def test_the_episode_record_is_the_common_figures_then_the_envs():
    env = _toy(max_steps=20)
    record, _ = fly(ToyPilot(), env, 2)
    flight = fly_lockstep(_Pilots(1), [env], [2])[0]
    assert {k: v for k, v in record.items() if k != "distracted_fraction"} == episode_record(flight, None)
    # the toy env reports waypoints_caught, an INFO_FIELDS entry
    assert list(record)[:6] == ["seed", "reward", "steps", "crash", "crash_cause", "caught"]
    assert record["caught"] == 2


def test_bad_arguments_are_named():
    env = _toy()
    with pytest.raises(ValueError, match="envs, seeds and options"):
        fly_lockstep(_Pilots(1), [env], [0, 1])
    with pytest.raises(ValueError, match="at least one"):
        fly_lockstep(_Pilots(0), [], [])
    with pytest.raises(ValueError, match="max_steps must be a positive int"):
        fly(ToyPilot(), env, 0, max_steps=0)
    with pytest.raises(TypeError, match=r"options\[0\] must be a dict"):
        fly_lockstep(_Pilots(1), [env], [0], options=["spring"])
    with pytest.raises(TypeError, match="options must be a dict"):
        fly(ToyPilot(), env, 0, options=["spring"])

