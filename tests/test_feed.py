"""The view feed: what the control thread hands over, and what a snapshot encodes from it."""

from __future__ import annotations

import base64
import json
import time

import cv2
import numpy as np

from drivers import open_driver
from drivers.base import Frame
from robotctl.daemon.view_feed import ViewFeed
from robotctl.learners import make_learner
from robotctl.learners.base import Experience
from robotctl.loop.controller import StepRecord
from robotctl.vision import ColourClassifier
from tests.test_env import make_env


def record(state, action=(0.2, -0.4), detections=None, explored=True, step=3) -> StepRecord:
    """Step ``step`` of episode 1: in ``state`` it took ``action``; then it sensed
    ``detections``."""
    e = Experience(np.array(state), np.array(action), -0.1, np.array([0.5, 0.5]), False)
    info = {"distance": 0.1, "outcome": "", "detections": detections or {}}
    return StepRecord(1, step, e, True, 0.5, {}, 0.0, info, explored)


def offer_decision(feed, frame, policy, state=(0.4, 0.6), detections=None, step=3, **kw):
    """Step ``step - 1`` senses ``frame`` (and ``detections``), step ``step`` acts on it."""
    feed.offer(record([0.3, 0.3], detections=detections, step=step - 1), frame, policy)
    feed.offer(record(list(state), step=step, **kw), None, policy)


def sim_frame():
    with open_driver("sim://centre?seed=5") as sim:
        frame = sim.camera.renderer.render((2.0, 1.95, 0.3))
        clf = ColourClassifier.fit(sim.calibration_samples(["red"]))
    return Frame(frame), clf


def test_a_snapshot_tints_the_classified_pixels_and_carries_the_centroid_and_q_grid():
    frame, clf = sim_frame()
    where = clf.centroids(frame)
    assert where["red"] is not None
    policy = make_learner("wirefit", 2, 2, seed=0).snapshot()
    feed = ViewFeed(clf)
    assert feed.snapshot() is None  # nothing offered yet
    feed.offer(record([0.4, 0.6], step=0), frame, policy)
    feed.publish()
    assert feed.snapshot() is None  # the first step acted on the reset's sensing: no decision
    offer_decision(feed, frame, policy, detections=where)
    feed.publish()
    view = json.loads(feed.snapshot())
    assert view["seq"] == 1 and view["episode"] == 1 and view["step"] == 3
    assert view["state"] == [0.4, 0.6]
    assert view["random"] is True and view["action"] == [0.2, -0.4]
    assert view["centroids"]["red"] == [round(where["red"][0], 2), round(where["red"][1], 2)]
    assert view["colours"] == {"red": "#e53935"}
    jpeg = np.frombuffer(base64.b64decode(view["frame"]["jpeg"]), np.uint8)
    image = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
    assert image.shape == (240, 320, 3) and view["frame"]["source_size"] == [320, 240]
    # classified pixels are tinted towards the class colour, the others left alone
    bits = cv2.resize(clf.classify(frame), (320, 240), interpolation=cv2.INTER_NEAREST)
    raw = cv2.cvtColor(frame.data, cv2.COLOR_YUV2BGR_I420).astype(float)
    inside = bits != 0
    assert inside.sum() > 100
    tinted = image.astype(float)
    assert np.abs(tinted[~inside] - raw[~inside]).mean() < 4  # JPEG noise only
    red = np.array([53, 57, 229], float)  # BGR of #e53935
    assert np.abs(tinted[inside] - red).mean() < 0.7 * np.abs(raw[inside] - red).mean()
    value = view["value"]
    assert value["n"] == 21 and len(value["q"]) == 441 and all(
        isinstance(q, float) for q in value["q"])
    u, q = policy.wires(np.array([0.4, 0.6]))
    assert len(value["wires"]) == len(q)
    np.testing.assert_allclose(value["greedy"], u[np.argmax(q)], atol=1e-3)
    # Q on the grid is the policy's own: row i is the right wheel, column j the left
    grid = np.linspace(-1, 1, 21)
    expect = policy.q_values(np.array([0.4, 0.6]), np.array([[grid[5], grid[17]]]))[0]
    assert abs(value["q"][17 * 21 + 5] - expect) < 1e-3


def wait(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline
        time.sleep(0.005)


def test_the_feed_thread_encodes_only_while_a_view_asks_and_at_a_bounded_rate(monkeypatch):
    frame, clf = sim_frame()
    policy = make_learner("wirefit", 2, 2, seed=0).snapshot()
    monkeypatch.setattr("robotctl.daemon.view_feed.WATCH_S", 0.3)
    with ViewFeed(clf, min_period_s=0.1) as feed:
        for i in range(201):  # the control thread, nobody watching: no encoding at all
            feed.offer(record([0.4, 0.6], step=i), frame, policy)
        time.sleep(0.2)
        assert feed.encodings == 0 and feed.snapshot() is None
        wait(lambda: feed.encodings == 1)  # the first ask wakes the feed: the latest step
        assert json.loads(feed.snapshot())["seq"] == 200
        # a view polling while the robot steps every 2 ms, for a second at least and until 5
        # more frames (a loaded machine may starve the feed thread): one per 0.1 s at most
        t0, first = time.monotonic(), feed.encodings
        while time.monotonic() - t0 < 1.0 or (feed.encodings - first < 5
                                              and time.monotonic() - t0 < 20):
            i += 1
            feed.offer(record([0.4, 0.6], step=i), frame, policy)
            feed.snapshot()
            time.sleep(0.002)
        elapsed, encoded = time.monotonic() - t0, feed.encodings - first
        assert 5 <= encoded <= elapsed / 0.1 + 1, (encoded, elapsed)
        view = json.loads(feed.snapshot())
        assert view["seq"] > 200 and view["seq"] == feed.encoded_seq
        # the view goes away: after WATCH_S the feed stops encoding
        time.sleep(0.5)
        done = feed.encodings
        for _ in range(100):
            i += 1
            feed.offer(record([0.4, 0.6], step=i), frame, policy)
            time.sleep(0.003)
        assert feed.encodings - done <= 1


def test_the_random_policy_is_not_asked_for_a_greedy_action_from_the_server_thread():
    frame, clf = sim_frame()
    learner = make_learner("random", 2, 2, seed=0)
    policy = learner.snapshot()
    before = learner.rng.bit_generator.state
    feed = ViewFeed(clf, min_period_s=0.0)
    offer_decision(feed, frame, policy)
    feed.publish()
    value = json.loads(feed.snapshot())["value"]
    assert learner.rng.bit_generator.state == before  # the control thread's stream untouched
    assert value["greedy"] is None and value["wires"] is None  # it values every action alike


def test_live_frames_while_the_robot_moves_change_nothing_it_senses():
    """A watched run takes previews between the slices of every hold; its states, rewards,
    sensing frames, wheel commands and hold lengths are those of the same run unwatched."""
    actions = ([0.8, 0.3], [-0.5, 0.5], [1.0, 1.0])

    def run(watched: bool):
        with open_driver("sim://centre?seed=1") as driver:
            env = make_env(driver, action_s=0.5)
            feed = ViewFeed(env.classifier, min_period_s=0.0)
            if watched:
                feed.snapshot()  # a view asks: the feed watches
            env.motion.watcher = feed.previews(env.camera)
            policy = make_learner("wirefit", 2, 2, seed=0).snapshot()
            state, info = env.reset()
            sensed = []
            for step, action in enumerate(actions):
                state, reward, *_, info = env.step(np.array(action))
                sensed.append((state.tolist(), reward, env.last_frame.data.tobytes()))
                feed.offer(record(state.tolist(), action, info["detections"], step=step),
                           env.last_frame, policy)
            env.step(np.array([0.6, -0.6]))  # moves the patch: previews newer than any decision
            feed.publish()
            return sensed, list(driver.events), driver.commands, feed

    plain, plain_events, plain_commands, unwatched = run(False)
    live, events, commands, feed = run(True)
    assert live == plain and commands == plain_commands
    assert [e for e in events if e.kind != "preview"] == plain_events
    assert not any(e.kind == "preview" for e in plain_events)
    assert json.loads(unwatched.snapshot())["live"] is False  # the last step's sensing
    # previews come only while a wheel command is held, never within a slice of its stop
    held = []
    for i, e in enumerate(events):
        if e.kind == "preview":
            command = next(c for c in reversed(events[:i]) if c.kind == "wheels")
            stop = next(c for c in events[i:] if c.kind == "wheels")
            assert command.wheels != (0.0, 0.0) and stop.wheels == (0.0, 0.0)
            assert stop.time_s - e.time_s >= 0.08 - 1e-9
            held.append(command.time_s)
    # 0.5 s holds: previews at 0.08 ... 0.40 s, fewer when one took long (a loaded machine)
    counts = [held.count(t) for t in sorted(set(held))]
    assert len(counts) == len(actions) + 1 and all(1 <= n <= 5 for n in counts), counts
    view = json.loads(feed.snapshot())
    assert view["live"] is True and view["seq"] == len(actions) - 1
    assert view["frame_seq"] > len(actions) and view["centroids"]["red"] is not None
