"""Wire fitting (Gaskett, Wettergreen & Zelinsky 1999): Q-learning with continuous actions.

An MLP maps the state ``x`` to ``n`` wires, each an action ``u_i`` in [-1, 1]^action_dim (tanh
outputs) and a value ``q_i``. The value of any action ``u`` is interpolated (seed eqs. 15-18)::

    Q(x, u) = wsum / norm,   wsum = sum_i q_i / dist_i,   norm = sum_i 1 / dist_i
    dist_i  = ||u - u_i||^2 + c (q_max - q_i) + eps

so ``max_u Q(x, u) = max_i q_i``, reached at the best wire's action: Q-learning needs no search.
A sample is learned by minimising ``1/2 (Q(x, u) - Q_t)^2`` by back-propagation through the
interpolator (eqs. 20-22) into the network. After each new sample,
``replay`` past ones are re-presented (persistent excitation). ``batch_size=1`` is the seed's
incremental back-propagation, one update per sample; the default presents the new sample and its
replays in order in chunks of ``batch_size`` with summed gradients: on the centre-task twin that
learned better (it affords 4x the replay) in 40% of the CPU time.

Two defaults depart from the seed, measured on the centre task (BENCHMARKS.md):

* ``activation="relu"``: rectifier hidden units instead of tanh. The centre task's value is a
  cone, ``-|x - x*|``, and its tip is where precision matters: rectifiers bend sharply where tanh
  units round it off. (A tanh network with zero biases also starts as an odd function of the
  centred state, while the cone is even; random initial biases shortened the parameter test's
  plateau at the mean reward, rectifiers removed it.)
* ``optimizer="adam"``: Adam (Kingma & Ba) with ``beta1 = momentum``, ``beta2 = 0.999``, instead
  of momentum SGD (eq. 14, ``optimizer="momentum"``): a step of about ``lr`` per weight whatever
  the scale of its gradient.

Eq. 21 treats ``q_max`` as a constant and is wrong for the best wire (the seed's caveat).
``qmax_grad="exact"`` adds the missing term (every ``dist_i`` depends on ``q_max``), which matches
finite differences; ``"skip"`` is the seed's fix: no gradient for the best wire's ``q``.

Targets: ``target="q"`` uses ``Q_t = r + gamma max_i q_i(x')``. ``target="advantage"`` is advantage
learning (Harmon & Baird, as Gaskett uses it, time step 1) with the wires holding A(x, u)::

    A_t = V(x) + (r + gamma V(x') - V(x)) / k,    V(x) = max_i q_i(x),   k = advantage_k

``k = 1`` gives Q-learning back. Terminal transitions do not bootstrap (``V(x') = 0``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from robotctl.common.atomic_files import save_npz
from robotctl.common.checks import (
    count,
    finite,
    require,
)
from robotctl.errors import CheckpointError, ConfigError, DivergedError
from robotctl.learners.base import Experience, Learner, check_dims
from robotctl.learners.replay import REPLAY_MODES, ReplayBuffer
from robotctl.learners.wire_net import ACTIVATIONS, Interpolation, WireNet, wire_q

QMAX_GRADS = ("exact", "skip")
TARGETS = ("q", "advantage")
OPTIMIZERS = ("adam", "momentum")

# Adam's second-moment decay and the floor of its denominator (Kingma & Ba's defaults).
_ADAM_BETA2 = 0.999
_ADAM_EPS = np.float64(1e-8)

# Scalars of the update's ufunc calls as numpy floats (see wire_net).
_ZERO, _ONE = np.float64(0.0), np.float64(1.0)


@dataclass(frozen=True)
class WireFitConfig:
    """Hyper-parameters of the wire-fitting learner (defaults tuned on the centre-task twin)."""

    hidden: tuple[int, ...] = (32, 32)
    """Widths of the hidden layers of the MLP: 1 to 8 layers of 1 to 1024 units (at most 8 M
    weights, ~200 MB with Adam's moments)."""
    activation: str = "relu"
    """Hidden units: "relu" (rectifiers) or "tanh" (the seed's)."""
    n_wires: int = 8
    """Number of wires (action, value) the network outputs per state, in [1, 256]."""
    optimizer: str = "adam"
    """Weight updates: "adam" (Adam, ``beta1 = momentum``) or "momentum" (the seed's momentum
    SGD, eq. 14)."""
    lr: float = 0.002
    """Learning rate of the back-propagation, > 0: Adam's step size per weight, or momentum
    SGD's factor on the gradient summed over a batch."""
    momentum: float = 0.9
    """Momentum of the weight updates (eq. 14; Adam's ``beta1``), in [0, 1)."""
    gamma: float = 0.8
    """Discount factor, in [0, 1]."""
    smoothing: float = 0.01
    """Smoothing constant ``c`` of the interpolation (eq. 18), >= 0."""
    eps: float = 1e-3
    """``eps`` of eq. 18 (> 0): keeps ``dist_i`` positive; larger values smooth Q."""
    qmax_grad: str = "exact"
    """Gradient for the best wire's value: "exact" (matches finite differences) or "skip"."""
    target: str = "advantage"
    """Learning target: "q" (Q-learning) or "advantage" (advantage learning, see module doc)."""
    advantage_k: float = 0.5
    """Advantage scale ``k`` in (0, 1] for ``target="advantage"`` (1 is Q-learning)."""
    replay: int = 128
    """Past transitions re-presented after each new one (persistent excitation), in
    [0, 10^4]; 0 turns it off."""
    replay_mode: str = "random"
    """Which past transitions: "random" (uniform, with replacement) or "recent" (the latest)."""
    replay_capacity: int = 10_000
    """Transitions the replay buffer keeps (oldest dropped first), in [1, 10^6] (~300 MB with
    16-dimensional states)."""
    batch_size: int = 16
    """Transitions per gradient step: the new one and its replays are presented in order, in
    chunks of this many with their gradients summed, in [1, 10^4]. 1 is the seed's one update
    per sample."""
    backprop_iters: int = 1
    """Back-propagation steps per chunk (the seed's "back-propagation iterations" per sample),
    in [1, 1000]."""
    wire_spread: float = 0.8
    """Initial wire actions fill [-wire_spread, wire_spread]^action_dim (a maximin Latin
    hypercube), in (0, 1)."""
    q_init: float = 0.0
    """Initial wire values (the output biases), in reward units."""
    state_low: tuple[float, ...] = (0.0,)
    """Lower state bound per dimension (or one value for all); the network sees states mapped
    from [state_low, state_high] to [-1, 1]."""
    state_high: tuple[float, ...] = (1.0,)
    """Upper state bound per dimension (or one value for all)."""

    def __post_init__(self) -> None:
        checks = [
            ("hidden", 1 <= len(self.hidden) <= 8 and all(count(h, 1, 1024) for h in self.hidden),
             "1 to 8 widths in [1, 1024]"),
            ("activation", self.activation in ACTIVATIONS, f"one of {ACTIVATIONS}"),
            ("optimizer", self.optimizer in OPTIMIZERS, f"one of {OPTIMIZERS}"),
            ("n_wires", count(self.n_wires, 1, 256), "an integer in [1, 256]"),
            ("lr", finite(self.lr) and self.lr > 0, "a finite number > 0"),
            ("momentum", 0 <= self.momentum < 1, "in [0, 1)"),
            ("gamma", 0 <= self.gamma <= 1, "in [0, 1]"),
            ("smoothing", finite(self.smoothing) and self.smoothing >= 0, "a finite number >= 0"),
            ("eps", finite(self.eps) and self.eps > 0, "a finite number > 0"),
            ("qmax_grad", self.qmax_grad in QMAX_GRADS, f"one of {QMAX_GRADS}"),
            ("target", self.target in TARGETS, f"one of {TARGETS}"),
            ("advantage_k", 0 < self.advantage_k <= 1, "in (0, 1]"),
            ("replay", count(self.replay, 0, 10**4), "an integer in [0, 10000]"),
            ("replay_mode", self.replay_mode in REPLAY_MODES, f"one of {REPLAY_MODES}"),
            ("replay_capacity", count(self.replay_capacity, 1, 10**6),
             "an integer in [1, 1000000]"),
            ("batch_size", count(self.batch_size, 1, 10**4), "an integer in [1, 10000]"),
            ("backprop_iters", count(self.backprop_iters, 1, 1000), "an integer in [1, 1000]"),
            ("wire_spread", 0 < self.wire_spread < 1, "in (0, 1)"),
            ("q_init", finite(self.q_init), "a finite number"),
            ("state_low", all(finite(v) for v in self.state_low), "finite numbers"),
            ("state_high", all(finite(v) for v in self.state_high), "finite numbers"),
        ]
        for name, ok, expected in checks:
            require(name, getattr(self, name), ok, expected)


def _bounds(low: tuple[float, ...], high: tuple[float, ...], dim: int) -> tuple[np.ndarray, ...]:
    """Per-dimension state bounds from one value or ``dim`` values each."""
    arrays = []
    for name, values in (("state_low", low), ("state_high", high)):
        if len(values) not in (1, dim):
            raise ConfigError(f"wirefit.{name}: expected 1 or {dim} values, got {len(values)}")
        arrays.append(np.broadcast_to(np.asarray(values, dtype=float), (dim,)).copy())
    if np.any(arrays[1] <= arrays[0]):
        raise ConfigError(f"wirefit.state_high: must exceed state_low, got {low} and {high}")
    return arrays[0], arrays[1]


def td_target(
    r: np.ndarray, done: np.ndarray, v: np.ndarray, v_next: np.ndarray, cfg: WireFitConfig,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Learning target per row: ``r + gamma v_next`` (Q-learning) or the advantage-learning
    ``v + (r + gamma v_next - v) / k``; ``v_next`` counts 0 where ``done``. ``v``, ``v_next``:
    the best wire's value in the state and the next state. ``out``: where to write it."""
    out = np.multiply(v_next, np.float64(cfg.gamma), out=out)
    np.copyto(out, _ZERO, where=done)
    out += r
    if cfg.target == "advantage":
        out -= v
        out /= np.float64(cfg.advantage_k)
        out += v
    return out


class WireFitPolicy:
    """A frozen copy of a wire-fitting model (see :class:`robotctl.learners.base.WirePolicy`)."""

    def __init__(self, net: WireNet, smoothing: float, eps: float) -> None:
        self._net, self._c, self._eps = net, smoothing, eps

    def wires(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wire actions (n, action_dim) in [-1, 1] and values (n,) in ``state``."""
        u, q, _ = self._net.forward(np.asarray(state, dtype=float)[None])
        return u[0], q[0]

    def greedy(self, state: np.ndarray) -> np.ndarray:
        """The best wire's action (the argmax of the interpolated Q), shape (action_dim,)."""
        u, q = self.wires(state)
        return u[np.argmax(q)]

    def q_values(self, state: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Interpolated Q(state, a) for each row of ``actions`` (M, action_dim); returns (M,)."""
        u, q = self.wires(state)
        return wire_q(u, q, np.asarray(actions, dtype=float), self._c, self._eps)

    def values(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Q(states[i], actions[i]) for paired rows ``(M, state_dim)``, ``(M, action_dim)``:
        one forward pass for all M states; returns (M,)."""
        u, q, _ = self._net.forward(np.asarray(states, dtype=float).reshape(len(actions), -1))
        return wire_q(u, q, np.asarray(actions, dtype=float), self._c, self._eps)


@functools.cache
def _chunk_order(rows: int, batch_size: int) -> np.ndarray:
    """Row order that puts, for each chunk of ``batch_size``, its ``m`` states (rows ``j`` to
    ``j + m`` of ``rows`` states) before its next states (the same rows after them)."""
    order = []
    for j in range(0, rows, batch_size):
        chunk = list(range(j, min(j + batch_size, rows)))
        order += chunk + [rows + i for i in chunk]
    return np.array(order)


class _Update:
    """Preallocated arrays for one update on ``m`` transitions. Contiguous ones where ufuncs
    run several times: on a strided view numpy loops row by row."""

    def __init__(self, net: WireNet, m: int) -> None:
        n, d = net.n_wires, net.action_dim
        self.outs = [np.empty((2 * m, size)) for size in net.sizes[1:]]
        self.zeros = [np.zeros_like(z) for z in self.outs[:-1]]
        self.acts = [z[:m] for z in self.outs[:-1]]  # hidden layers' outputs for the states
        self.hidden = net.hidden_buffers(m)
        self.q = np.empty((2 * m, n))
        self.q_flat, self.q_states = self.q.reshape(-1), self.q[:m]
        self.best, self.flat_best = np.empty(2 * m, dtype=np.intp), np.empty(2 * m, dtype=np.intp)
        self.row_starts = np.arange(2 * m) * n
        self.v = np.empty(2 * m)
        self.v_column, self.best_column = self.v[:m, None], self.best[:m, None]
        self.u, self.uu = np.empty((m, n, d)), np.empty((m, n, d))
        self.u_flat = self.u.reshape(m, n * d)
        self.target, self.err = np.empty(m), np.empty((m, 1))
        self.target_column, self.err_column = self.target[:, None], self.err[..., None]
        self.v_states, self.v_next = self.v[:m], self.v[m:]
        self.du, self.dq = np.empty((m, n, d)), np.empty((m, n))
        self.g = np.empty((m, n * (d + 1)))  # dL/d(output layer): wire actions', then values'
        self.g_u, self.g_q = self.g[:, : n * d].reshape(m, n, d), self.g[:, n * d :]
        self.interpolation = Interpolation((m,), n, d)


class WireFitLearner(Learner):
    """Wire fitting trained by back-propagation (Adam or momentum SGD) with replay (persistent
    excitation).

    Args:
        state_dim: length of a state vector.
        action_dim: length of an action vector (each component in [-1, 1]).
        config: hyper-parameters; ``None`` uses the tuned defaults.
        seed: seeds every random choice (initial weights, replay picks).
    """

    kind = "wirefit"

    def __init__(
        self, state_dim: int, action_dim: int, config: WireFitConfig | None = None, seed: int = 0
    ) -> None:
        check_dims("wirefit", state_dim, action_dim)
        self.config = cfg = config if config is not None else WireFitConfig()
        self.state_dim, self.action_dim, self.seed = state_dim, action_dim, seed
        self.rng = np.random.default_rng(seed)
        low, high = _bounds(cfg.state_low, cfg.state_high, state_dim)
        self.net = WireNet(state_dim, action_dim, cfg.hidden, cfg.n_wires, low, high,
                           activation=cfg.activation)
        self.net.initialise(self.rng, cfg.wire_spread, cfg.q_init)
        # momentum SGD's velocity or Adam's mean, and Adam's mean squared gradient: rows of one
        # array (and the gradient and its square), so that Adam updates both in one call
        self._moments = np.zeros((2, len(self.net.theta)))
        self.velocity, self.second_moment = self._moments
        self._grad_and_square = np.zeros((2, len(self.net.theta)))
        self._grad = self._grad_and_square[0]
        self._grad_views = self.net.views(self._grad)
        # full rows, not a column to broadcast: numpy is twice as fast without broadcasting
        self._adam_decay = np.repeat([[cfg.momentum], [_ADAM_BETA2]], len(self.net.theta), 1)
        self._adam_gain = 1.0 - self._adam_decay
        self._c, self._eps = np.float64(cfg.smoothing), np.float64(cfg.eps)
        self._momentum, self._lr = np.float64(cfg.momentum), np.float64(cfg.lr)
        self._work: dict[int, _Update] = {}  # per chunk size
        self.replay = ReplayBuffer(cfg.replay_capacity, state_dim, action_dim)
        self.updates = 0

    def learn(self, experience: Experience) -> None:
        """Learn the new transition, then re-present ``config.replay`` past ones."""
        cfg, buf, net = self.config, self.replay, self.net
        s = np.asarray(experience.state, dtype=float).reshape(1, self.state_dim)
        a = np.asarray(experience.action, dtype=float).reshape(1, self.action_dim)
        s2 = np.asarray(experience.next_state, dtype=float).reshape(1, self.state_dim)
        r = np.array([float(experience.reward)])
        done = np.array([bool(experience.done)])
        idx = buf.pick(cfg.replay, cfg.replay_mode, self.rng)
        rows = len(idx) + 1
        # chunk j's states then its next states, contiguous: each update propagates both at once
        states = np.concatenate([s, buf.states[idx], s2, buf.next_states[idx]])
        x = net.normalise(states[_chunk_order(rows, cfg.batch_size)])
        actions = np.concatenate([a, buf.actions[idx]])
        rewards = np.concatenate([r, buf.rewards[idx]])
        dones = np.concatenate([done, buf.dones[idx]])
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is checked below
            for j in range(0, rows, cfg.batch_size):
                m = min(cfg.batch_size, rows - j)
                work = self._work.get(m) or self._work.setdefault(m, _Update(net, m))
                k = slice(j, j + m)
                for _ in range(cfg.backprop_iters):
                    self._update(work, x[2 * j : 2 * (j + m)], actions[k], rewards[k], dones[k])
        if not np.isfinite(self.net.theta).all():
            raise DivergedError(
                f"wire fitting diverged at update {self.updates}: its weights are no longer "
                f"finite (lr {cfg.lr}, advantage_k {cfg.advantage_k}); lower wirefit.lr or "
                "raise advantage_k")
        buf.add(s[0], a[0], r[0], s2[0], done[0])

    def _update(self, work: _Update, x: np.ndarray, a: np.ndarray, r: np.ndarray,
                done: np.ndarray) -> None:
        """One optimizer step on the summed loss 1/2 (Q(s, a) - target)^2 over the ``m`` rows:
        ``x`` (2m, state_dim) holds the normalised states then next states."""
        cfg, net, w = self.config, self.net, work
        m, nd = len(a), net.n_wires * net.action_dim
        out = net.propagate(x, w.outs, w.zeros)
        np.copyto(w.q, out[:, nd:])  # the wire values of the states, then of the next states
        w.q.argmax(1, out=w.best)
        np.add(w.best, w.row_starts, out=w.flat_best)
        w.q_flat.take(w.flat_best, out=w.v)  # V(s) then V(s'): faster than a max
        np.tanh(out[:m, :nd], out=w.u_flat)
        td_target(r, done, w.v_states, w.v_next, cfg, out=w.target)
        value = w.interpolation.grad(w.u, w.q_states, w.v_column, w.best_column, a, self._c,
                                     self._eps, cfg.qmax_grad, w.dq, w.du)
        err = np.subtract(value, w.target_column, out=w.err)
        w.du *= w.err_column
        np.multiply(w.dq, err, out=w.g_q)
        np.multiply(w.u, w.u, out=w.uu)
        np.subtract(_ONE, w.uu, out=w.uu)
        np.multiply(w.du, w.uu, out=w.g_u)  # through the wire actions' tanh
        net.backpropagate(w.g, [x[:m], *w.acts], self._grad_views, w.hidden)
        self.updates += 1
        g = self._grad
        if cfg.optimizer == "momentum":
            self.velocity *= self._momentum
            g *= self._lr
            self.velocity -= g
            self.net.theta += self.velocity
            return
        b1, t = cfg.momentum, self.updates
        g2 = self._grad_and_square
        np.multiply(g, g, out=g2[1])
        g2 *= self._adam_gain  # (1 - beta1) g, (1 - beta2) g^2
        self._moments *= self._adam_decay
        self._moments += g2
        step = np.float64(cfg.lr * math.sqrt(1.0 - _ADAM_BETA2**t) / (1.0 - b1**t))
        d = g2[1]
        np.sqrt(self.second_moment, out=d)
        d += _ADAM_EPS
        np.divide(self.velocity, d, out=d)
        d *= step
        self.net.theta -= d

    def snapshot(self) -> WireFitPolicy:
        """An independent frozen copy (the weights are copied, ~2,000 floats by default)."""
        return WireFitPolicy(self.net.copy(), self.config.smoothing, self.config.eps)

    def save(self, path: Path, *, extra: dict | None = None) -> None:
        """Checkpoint weights, optimizer state, replay buffer and rng: a loaded learner continues
        bit-identically."""
        arrays = {"theta": self.net.theta, "velocity": self.velocity,
                  "second_moment": self.second_moment, **self.replay.arrays()}
        meta = {
            "config": asdict(self.config),
            "state_dim": self.state_dim,
            "action_dim": self.action_dim,
            "seed": self.seed,
            "updates": self.updates,
            "rng": self.rng.bit_generator.state,
        }
        save_npz(path, self.kind, arrays, meta, extra)

    @classmethod
    def restore(cls, arrays: dict[str, np.ndarray], meta: dict, where: str) -> WireFitLearner:
        """Rebuild a learner from :meth:`save` output; ``where`` names the file in errors."""
        try:
            saved = meta["config"]
            missing = sorted(f.name for f in fields(WireFitConfig) if f.name not in saved)
            if missing:
                raise CheckpointError(
                    f"{where}: wirefit checkpoint from an older robotctl (its config has no "
                    f"{', '.join(missing)}): its weights do not fit this learner; train anew")
            config = WireFitConfig(
                **{k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()}
            )
            learner = cls(meta["state_dim"], meta["action_dim"], config, meta["seed"])
            theta, velocity = arrays["theta"], arrays["velocity"]
            second_moment = arrays["second_moment"]
            learner.rng.bit_generator.state = meta["rng"]
            learner.updates = meta["updates"]
        except (KeyError, TypeError, ValueError) as e:
            raise CheckpointError(f"{where}: bad wirefit checkpoint ({e!r})") from e
        if theta.shape != learner.net.theta.shape or not (
                velocity.shape == second_moment.shape == theta.shape):
            raise CheckpointError(
                f"{where}: weights have shape {theta.shape}, the config needs "
                f"{learner.net.theta.shape}"
            )
        learner.net.theta[:] = theta
        learner.velocity[:] = velocity
        learner.second_moment[:] = second_moment
        learner.replay.restore(arrays, where)
        return learner
