"""Wire fitting: the interpolator and its gradients against finite differences, learning,
checkpoints, determinism, snapshots; and the learner registry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robotctl.errors import CheckpointError, ConfigError, DivergedError
from robotctl.learners import (
    LEARNERS,
    Experience,
    RasterConfig,
    WireFitConfig,
    load_checkpoint,
    make_learner,
)
from robotctl.learners.wire_net import ACTIVATIONS, WireNet, wire_q, wire_q_grad
from robotctl.learners.wirefit import td_target
from robotctl.loop.learner_thread import LearnerError, LearnerThread

C, EPS = 0.05, 1e-3


def central_diff(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """d f / d x by central differences; ``f`` maps an array like ``x`` to a float."""
    grad = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        grad[i] = (f(xp) - f(xm)) / (2 * h)
    return grad


def random_wires(seed: int, n: int = 6, d: int = 2):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-0.9, 0.9, (n, d))
    q = rng.permutation(np.linspace(-1.0, 0.0, n)) + rng.uniform(-0.05, 0.05, n)  # no ties
    return u, q, rng


def actions_to_probe(u, q, rng):
    """A random action, one near the best wire, one near another wire."""
    best, other = np.argmax(q), np.argmin(q)
    return [rng.uniform(-1, 1, u.shape[1]), u[best] + 0.03, u[other] - 0.02]


@pytest.mark.parametrize("seed", range(4))
def test_exact_gradients_match_finite_differences(seed):
    u, q, rng = random_wires(seed)
    for a in actions_to_probe(u, q, rng):
        _, dq, du = wire_q_grad(u, q, a, C, EPS, "exact")
        fd_q = central_diff(lambda qq, a=a: float(wire_q(u, qq, a, C, EPS)), q)
        fd_u = central_diff(lambda uu, a=a: float(wire_q(uu, q, a, C, EPS)), u)
        np.testing.assert_allclose(dq, fd_q, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(du, fd_u, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("seed", range(4))
def test_skip_zeroes_the_best_wire_and_is_exact_elsewhere(seed):
    u, q, rng = random_wires(seed)
    best = np.argmax(q)
    for a in actions_to_probe(u, q, rng):
        _, dq, du = wire_q_grad(u, q, a, C, EPS, "skip")
        fd_q = central_diff(lambda qq, a=a: float(wire_q(u, qq, a, C, EPS)), q)
        assert dq[best] == 0.0
        others = np.arange(len(q)) != best
        np.testing.assert_allclose(dq[others], fd_q[others], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(du, wire_q_grad(u, q, a, C, EPS, "exact")[2])


def test_seed_equations_21_22_hold_except_eq21_at_the_best_wire():
    u, q, rng = random_wires(7)
    a = u[np.argmax(q)] + 0.1
    best = np.argmax(q)
    dist = ((a - u) ** 2).sum(1) + C * (q.max() - q) + EPS
    norm, wsum = (1 / dist).sum(), (q / dist).sum()
    eq21 = (norm * (dist + q * C) - wsum * C) / (norm * dist) ** 2
    eq22 = ((wsum - norm * q) * 2)[:, None] * (u - a) / ((norm * dist) ** 2)[:, None]
    _, dq, du = wire_q_grad(u, q, a, C, EPS, "exact")
    others = np.arange(len(q)) != best
    np.testing.assert_allclose(dq[others], eq21[others], rtol=1e-10)
    np.testing.assert_allclose(du, eq22, rtol=1e-10)
    assert abs(dq[best] - eq21[best]) > 1e-3  # eq. 21 misses the q_max term (seed's caveat)


@pytest.mark.parametrize("activation", ACTIVATIONS)
def test_gradients_through_network_weights_match_finite_differences(activation):
    rng = np.random.default_rng(3)
    net = WireNet(2, 2, (5, 4), 3, np.zeros(2), np.ones(2), activation=activation)
    net.theta[:] = rng.normal(0, 0.7, net.theta.shape)
    states, actions = rng.random((4, 2)), rng.uniform(-1, 1, (4, 2))
    target = rng.uniform(-1, 0, 4)

    def loss(theta):
        other = WireNet(2, 2, (5, 4), 3, np.zeros(2), np.ones(2), theta, activation)
        u, q, _ = other.forward(states)
        return float(0.5 * ((wire_q(u, q, actions, C, EPS) - target) ** 2).sum())

    u, q, acts = net.forward(states)
    value, dq, du = wire_q_grad(u, q, actions, C, EPS, "exact")
    err = (value - target)[:, None]
    grad = np.zeros_like(net.theta)
    net.backward(acts, u, du * err[..., None], dq * err, net.views(grad))
    np.testing.assert_allclose(grad, central_diff(loss, net.theta.copy()), rtol=1e-5, atol=1e-8)


def one_step(optimizer: str, lr: float):
    """One learn() without replay: the weights after it, before it and dL/dtheta (finite
    differences, the target held fixed: semi-gradient)."""
    cfg = WireFitConfig(hidden=(6,), n_wires=3, lr=lr, momentum=0.0, replay=0, gamma=0.9,
                        target="q", optimizer=optimizer)
    learner = make_learner("wirefit", 2, 2, cfg, seed=1)
    s, a, s2 = np.array([0.3, 0.6]), np.array([0.2, -0.5]), np.array([0.4, 0.5])
    net = learner.net.copy()
    _, q2, _ = net.forward(s2[None])
    target = -0.2 + 0.9 * q2.max()

    def loss(theta):
        other = WireNet(2, 2, (6,), 3, np.zeros(2), np.ones(2), theta, cfg.activation)
        u, q, _ = other.forward(s[None])
        return float(0.5 * (wire_q(u, q, a[None], cfg.smoothing, cfg.eps)[0] - target) ** 2)

    grad = central_diff(loss, net.theta.copy())
    learner.learn(Experience(s, a, -0.2, s2, False))
    return learner.net.theta, net.theta, grad


def test_one_momentum_step_descends_the_loss_gradient():
    """momentum 0: theta moves by -lr * dL/dtheta."""
    after, before, grad = one_step("momentum", 0.01)
    np.testing.assert_allclose(after, before - 0.01 * grad, rtol=1e-7, atol=1e-10)


def test_one_adam_step_moves_each_weight_by_lr_against_its_gradient():
    """Adam's first step (bias-corrected) is -lr * sign(g) per weight, whatever |g|."""
    after, before, grad = one_step("adam", 0.002)
    clear = np.abs(grad) > 1e-3  # the rest: weights the sample barely reaches, or not at all
    assert clear.sum() > 20
    np.testing.assert_allclose((after - before)[clear], -0.002 * np.sign(grad[clear]), rtol=1e-3)
    assert np.abs(after - before).max() <= 0.002 * (1 + 1e-9)


def test_td_targets_by_hand():
    r, done = np.array([-0.2, -1.0]), np.array([False, True])
    v, v_next = np.array([-0.5, -0.5]), np.array([-0.4, -0.3])
    q = td_target(r, done, v, v_next, WireFitConfig(gamma=0.9, target="q"))
    np.testing.assert_allclose(q, [-0.2 - 0.36, -1.0])
    adv = td_target(
        r, done, v, v_next, WireFitConfig(gamma=0.9, target="advantage", advantage_k=0.5)
    )
    np.testing.assert_allclose(adv, [-0.5 + (-0.56 + 0.5) / 0.5, -0.5 + (-1.0 + 0.5) / 0.5])


@pytest.mark.parametrize("seed", range(3))
def test_max_of_interpolation_is_the_best_wire(seed):
    u, q, rng = random_wires(seed, n=8)
    actions = rng.uniform(-1, 1, (20_000, 2))
    values = wire_q(u, q, actions, C, EPS)
    assert values.max() <= q.max()
    best = u[np.argmax(q)][None]
    # eq. 15 is a limit eps -> 0+: there the best wire's action reaches q_max exactly
    assert wire_q(u, q, best, C, 1e-12)[0] == pytest.approx(q.max(), abs=1e-9)
    policy = make_learner("wirefit", 2, 2, seed=seed).snapshot()
    s = rng.random(2)
    wu, wq = policy.wires(s)
    assert policy.q_values(s, actions).max() <= wq.max()
    np.testing.assert_array_equal(policy.greedy(s), wu[np.argmax(wq)])


def test_initial_wires_are_spread_over_the_action_space():
    policy = make_learner("wirefit", 2, 2, seed=0).snapshot()
    for s in ([0.5, 0.5], [0.0, 1.0], [0.9, 0.2]):
        u, _ = policy.wires(np.array(s))
        assert np.all(np.abs(u) < 1)
        gaps = np.linalg.norm(u[:, None] - u[None], axis=-1)[np.triu_indices(len(u), 1)]
        assert gaps.min() > 0.2
        assert np.ptp(u, axis=0).min() > 1.0  # covers most of [-1, 1] in each component


def target_q(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """A value landscape to fit: -||u - g(x)|| with g(x) = 0.8 (2 x0 - 1, 1 - 2 x1)."""
    g = 0.8 * np.stack([2 * x[..., 0] - 1, 1 - 2 * x[..., 1]], axis=-1)
    return -np.linalg.norm(u - g, axis=-1)


@pytest.mark.parametrize("mode, batch_size", [("random", 1), ("recent", 1), ("random", 4)])
def test_supervised_fit_reduces_error(mode, batch_size):
    """Terminal transitions (no bootstrap) make the target the reward: plain regression."""
    cfg = WireFitConfig(replay=8, replay_mode=mode, batch_size=batch_size, target="q")
    learner = make_learner("wirefit", 2, 2, cfg, seed=0)
    rng = np.random.default_rng(1)
    test_x, test_u = rng.random((200, 2)), rng.uniform(-1, 1, (200, 2))

    def mse(policy):
        return float(np.mean((policy.values(test_x, test_u) - target_q(test_x, test_u)) ** 2))

    before = mse(learner.snapshot())
    for _ in range(400):
        x, u = rng.random(2), rng.uniform(-1, 1, 2)
        learner.learn(Experience(x, u, float(target_q(x, u)), x, done=True))
    after = mse(learner.snapshot())
    assert after < 0.1 * before  # measured 0.02-0.03 at 300 samples


def trained(seed: int = 0, steps: int = 60, config: WireFitConfig | None = None):
    learner = make_learner("wirefit", 2, 2, config or WireFitConfig(replay=4), seed=seed)
    feed(learner, steps)
    return learner


def feed(learner, steps: int, seed: int = 5) -> None:
    rng = np.random.default_rng(seed)
    for i in range(steps):
        s, a = rng.random(2), rng.uniform(-1, 1, 2)
        learner.learn(Experience(s, a, -float(rng.random()), rng.random(2), i % 17 == 16))


def test_same_seed_same_weights_other_seed_differs():
    a, b, c = trained(3), trained(3), trained(4)
    np.testing.assert_array_equal(a.net.theta, b.net.theta)
    assert not np.array_equal(a.net.theta, c.net.theta)


def test_snapshot_is_independent_of_further_learning():
    learner = trained()
    policy = learner.snapshot()
    s, actions = np.array([0.4, 0.7]), np.random.default_rng(0).uniform(-1, 1, (50, 2))
    before_q, before_w = policy.q_values(s, actions), policy.wires(s)
    feed(learner, 30, seed=9)
    np.testing.assert_array_equal(policy.q_values(s, actions), before_q)
    np.testing.assert_array_equal(policy.wires(s)[0], before_w[0])
    assert not np.array_equal(learner.snapshot().q_values(s, actions), before_q)


def test_checkpoint_round_trip_continues_bit_identically(tmp_path):
    learner = trained(config=WireFitConfig(replay=4, hidden=(16, 8), state_low=(0.0, -1.0)))
    path = tmp_path / "wf.npz"
    learner.save(path)
    loaded = load_checkpoint(path)
    assert loaded.kind == "wirefit" and loaded.config == learner.config
    s, actions = np.array([0.2, 0.9]), np.random.default_rng(0).uniform(-1, 1, (50, 2))
    np.testing.assert_array_equal(
        loaded.snapshot().q_values(s, actions), learner.snapshot().q_values(s, actions)
    )
    feed(learner, 20, seed=11)
    feed(loaded, 20, seed=11)  # replay picks come from the restored rng and buffer
    np.testing.assert_array_equal(loaded.net.theta, learner.net.theta)


@pytest.mark.parametrize("content", [b"", b"not a zip at all", b"PK\x03\x04truncated"])
def test_corrupt_checkpoint_names_the_path(tmp_path, content):
    path = tmp_path / "bad.npz"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match="bad.npz"):
        load_checkpoint(path)


def test_foreign_npy_files_are_rejected(tmp_path):
    plain = tmp_path / "plain.npz"
    with open(plain, "wb") as f:
        np.save(f, np.arange(3))
    header = tmp_path / "listheader.npz"
    np.savez(header, __header__=np.frombuffer(b"[1, 2]", dtype=np.uint8))
    for path in (plain, header):
        with pytest.raises(CheckpointError, match=path.name):
            load_checkpoint(path)


def test_missing_and_inconsistent_checkpoints(tmp_path):
    with pytest.raises(CheckpointError, match="nothing.npz"):
        load_checkpoint(tmp_path / "nothing.npz")
    path = tmp_path / "wf.npz"
    trained().save(path)
    data = dict(np.load(path))
    data["theta"] = data["theta"][:-1]
    np.savez(path, **data)
    with pytest.raises(CheckpointError, match="wf.npz.*shape"):
        load_checkpoint(path)


def test_a_checkpoint_from_before_adam_and_rectifiers_is_refused_by_name(tmp_path):
    """Its tanh weights would load into a rectifier network without a word: refuse it."""
    path = tmp_path / "old.npz"
    trained().save(path)
    data = dict(np.load(path))
    header = json.loads(data["__header__"].tobytes())
    for key in ("activation", "optimizer"):
        del header["meta"]["config"][key]
    data["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    del data["second_moment"]
    np.savez(path, **data)
    with pytest.raises(CheckpointError, match="old.npz: wirefit checkpoint from an older "
                       "robotctl .*activation, optimizer"):
        load_checkpoint(path)


def test_registry_makes_every_learner_and_checks_configs():
    assert LEARNERS == ("wirefit", "raster", "rbf", "random", "tabular", "compact")
    for name in (*LEARNERS[:4], "compact"):  # "tabular" takes a discrete task's mask
        dim = 1 if name in ("rbf", "compact") else 2  # these two learn a scalar action
        states = 8 if name == "compact" else 2  # compact reads a Khepera's eight IR readings
        policy = make_learner(name, states, dim, seed=0).snapshot()
        state = np.full(states, 0.5)
        action = policy.greedy(state)
        assert action.shape == (dim,) and np.all(np.abs(action) <= 1)
        assert policy.q_values(state, np.zeros((3, dim))).shape == (3,)
    with pytest.raises(ConfigError, match="unknown 'td3'"):
        make_learner("td3", 2, 2)
    with pytest.raises(ConfigError, match="'tabular' needs a task with discrete states"):
        make_learner("tabular", 2, 2)
    with pytest.raises(ConfigError, match="RasterConfig"):
        make_learner("wirefit", 2, 2, config=RasterConfig())


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"lr": 0.0}, "^lr: expected"),
        ({"momentum": 1.0}, "^momentum: expected"),
        ({"qmax_grad": "sometimes"}, "^qmax_grad: expected"),
        ({"activation": "sigmoid"}, "^activation: expected"),
        ({"optimizer": "sgd"}, "^optimizer: expected"),
        ({"replay_mode": "all"}, "replay_mode"),
        ({"wire_spread": 1.0}, "wire_spread"),
        ({"batch_size": 0}, "batch_size"),
        ({"target": "sarsa"}, "^target: expected"),
    ],
)
def test_bad_config_values_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        WireFitConfig(**kwargs)


def test_state_bounds_must_fit_the_state():
    with pytest.raises(ConfigError, match="state_low: expected 1 or 2 values, got 3"):
        make_learner("wirefit", 2, 2, WireFitConfig(state_low=(0.0, 0.0, 0.0)))
    with pytest.raises(ConfigError, match="state_high"):
        make_learner("wirefit", 2, 2, WireFitConfig(state_high=(0.0,)))


def test_divergence_is_one_clear_error_through_the_learner_thread(caplog):
    # Momentum SGD: a huge reward makes its step huge (Adam's steps stay near lr per weight).
    config = WireFitConfig(replay=0, batch_size=1, optimizer="momentum")
    learner = make_learner("wirefit", state_dim=2, action_dim=2, config=config, seed=0)
    huge = Experience(np.array([0.2, 0.3]), np.array([0.5, -0.5]), -1e300,
                      np.array([0.3, 0.3]), False)
    with pytest.raises(DivergedError, match=r"wire fitting diverged at update \d+: .*lower "
                                            "wirefit.lr"):
        learner.learn(huge)
        learner.learn(huge)
    thread = LearnerThread(make_learner("wirefit", state_dim=2, action_dim=2, config=config,
                                        seed=0), lockstep=True)
    failed = pytest.raises(LearnerError, match="^learner thread failed: wire fitting diverged")
    with failed, thread:  # offer() raises it, and so does stopping the thread
        for _ in range(3):
            thread.offer(huge)
    assert not [r for r in caplog.records if r.exc_info]  # our error: no traceback logged
