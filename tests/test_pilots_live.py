"""Live gaze over a real LSL outlet created here, and the mouse stand-in."""

import math
import time

import pylsl
import pytest

from guardian_policy.pilots.live_gaze import LSLGazeSource, MouseGaze


def _outlet(name: str) -> pylsl.StreamOutlet:
    info = pylsl.StreamInfo(name, "Gaze", 4, 120, "float32", f"{name}-uid")
    chans = info.desc().append_child("channels")
    for label in ("norm_x", "norm_y", "valid", "confidence"):
        chans.append_child("channel").append_child_value("label", label)
    return pylsl.StreamOutlet(info)


def test_round_trip_with_timestamps_and_validity():
    outlet = _outlet("gp-test-gaze")
    source = LSLGazeSource(name="gp-test-gaze", x_channel="norm_x", y_channel="norm_y",
                           valid_channel="valid", confidence_channel="confidence",
                           min_confidence=0.5, flip_y=True, timeout=5.0)
    # let the inlet connect before sending
    deadline = time.time() + 5
    while not outlet.have_consumers() and time.time() < deadline:
        time.sleep(0.01)
    t_sent = pylsl.local_clock()
    rows = [
        [0.25, 0.75, 1.0, 0.9],  # valid -> (0.25, 0.25) after the y flip
        [0.5, 0.5, 0.0, 0.9],  # the tracker says invalid (a blink)
        [0.5, 0.5, 1.0, 0.1],  # too little confidence
        [1.7, 0.5, 1.0, 0.9],  # off the view
        [float("nan"), 0.5, 1.0, 0.9],  # dropout
    ]
    for k, row in enumerate(rows):
        outlet.push_sample(row, t_sent + 0.01 * k)
    got = []
    deadline = time.time() + 5
    while len(got) < len(rows) and time.time() < deadline:
        source.poll()
        got = list(source.samples)
        time.sleep(0.01)
    assert len(got) == len(rows)
    first = got[0]
    assert first.valid and first.x == pytest.approx(0.25) and first.y == pytest.approx(0.25)
    assert [s.valid for s in got] == [True, False, False, False, False]
    # timestamps come back on our clock, 10 ms apart, at the time they were stamped
    assert got[1].t - got[0].t == pytest.approx(0.01, abs=1e-4)
    assert first.t == pytest.approx(t_sent - source.t0, abs=0.05)
    assert source.gaze(first.t + 0.005) == first
    source.close()


def test_unknown_channel_and_missing_stream_are_clear():
    outlet = _outlet("gp-test-gaze-2")  # noqa: F841 (kept alive while resolving)
    with pytest.raises(ValueError, match="x_channel must be a channel index or one of"):
        LSLGazeSource(name="gp-test-gaze-2", x_channel="gaze_x", timeout=5.0)
    with pytest.raises(TimeoutError, match="no LSL stream matches"):
        LSLGazeSource(name="no-such-tracker", timeout=0.3)


def test_mouse_maps_window_pixels_to_the_observation():
    pos = [(110, 60)]
    mouse = MouseGaze(lambda: pos[0], rect=(10, 10, 200, 100), clock=lambda: 1.5)
    s = mouse.gaze()
    assert s.valid and (s.x, s.y, s.t) == pytest.approx((0.5, 0.5, 1.5))
    pos[0] = (500, 60)
    assert not mouse.gaze().valid
    assert math.isfinite(mouse.gaze().t)
