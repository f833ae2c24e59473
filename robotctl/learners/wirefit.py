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

from robotctl.checkpoint import save_npz
from robotctl.checks import finite, require
from robotctl.errors import CheckpointError, ConfigError, DivergedError
from robotctl.learners.base import Experience, Learner, check_dims
from robotctl.learners.replay import REPLAY_MODES, ReplayBuffer

QMAX_GRADS = ("exact", "skip")
TARGETS = ("q", "advantage")
ACTIVATIONS = ("relu", "tanh")
OPTIMIZERS = ("adam", "momentum")

# Adam's second-moment decay and the floor of its denominator (Kingma & Ba's defaults).
_ADAM_BETA2 = 0.999
_ADAM_EPS = np.float64(1e-8)

# Scalars of the update's ufunc calls as numpy floats: numpy converts a Python float anew at each
# call, which costs about as much as the call itself on these small arrays.
_ZERO, _ONE, _MINUS_TWO = np.float64(0.0), np.float64(1.0), np.float64(-2.0)

# Output weights start this much smaller than Glorot, so every state starts with the spread
# wire layout of the output biases (field notes: wires spread over the action space mattered).
_OUT_INIT_SCALE = 0.1


@dataclass(frozen=True)
class WireFitConfig:
    """Hyper-parameters of the wire-fitting learner (defaults tuned on the centre-task twin)."""

    hidden: tuple[int, ...] = (32, 32)
    """Widths of the hidden layers of the MLP."""
    activation: str = "relu"
    """Hidden units: "relu" (rectifiers) or "tanh" (the seed's)."""
    n_wires: int = 8
    """Number of wires (action, value) the network outputs per state."""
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
    """Past transitions re-presented after each new one (persistent excitation); 0 turns it off."""
    replay_mode: str = "random"
    """Which past transitions: "random" (uniform, with replacement) or "recent" (the latest)."""
    replay_capacity: int = 10_000
    """Transitions the replay buffer keeps (oldest dropped first)."""
    batch_size: int = 16
    """Transitions per gradient step: the new one and its replays are presented in order, in
    chunks of this many with their gradients summed. 1 is the seed's one update per sample."""
    backprop_iters: int = 1
    """Back-propagation steps per chunk (the seed's "back-propagation iterations" per sample)."""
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
            ("hidden", len(self.hidden) > 0 and all(h >= 1 for h in self.hidden), "widths >= 1"),
            ("activation", self.activation in ACTIVATIONS, f"one of {ACTIVATIONS}"),
            ("optimizer", self.optimizer in OPTIMIZERS, f"one of {OPTIMIZERS}"),
            ("n_wires", self.n_wires >= 1, ">= 1"),
            ("lr", finite(self.lr) and self.lr > 0, "a finite number > 0"),
            ("momentum", 0 <= self.momentum < 1, "in [0, 1)"),
            ("gamma", 0 <= self.gamma <= 1, "in [0, 1]"),
            ("smoothing", finite(self.smoothing) and self.smoothing >= 0, "a finite number >= 0"),
            ("eps", finite(self.eps) and self.eps > 0, "a finite number > 0"),
            ("qmax_grad", self.qmax_grad in QMAX_GRADS, f"one of {QMAX_GRADS}"),
            ("target", self.target in TARGETS, f"one of {TARGETS}"),
            ("advantage_k", 0 < self.advantage_k <= 1, "in (0, 1]"),
            ("replay", self.replay >= 0, ">= 0"),
            ("replay_mode", self.replay_mode in REPLAY_MODES, f"one of {REPLAY_MODES}"),
            ("replay_capacity", self.replay_capacity >= 1, ">= 1"),
            ("batch_size", self.batch_size >= 1, ">= 1"),
            ("backprop_iters", self.backprop_iters >= 1, ">= 1"),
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


def wire_q(u: np.ndarray, q: np.ndarray, actions: np.ndarray, c: float, eps: float) -> np.ndarray:
    """Interpolated Q (eqs. 15-18). ``u`` (..., n, d), ``q`` (..., n), ``actions`` (..., d)."""
    lead = np.broadcast_shapes(u.shape[:-2], q.shape[:-1], actions.shape[:-1])
    dist = _Interpolation(lead, *u.shape[-2:]).dist(u, q, q.max(-1, keepdims=True), actions, c,
                                                     eps)
    w = 1.0 / dist
    return (w * q).sum(-1) / w.sum(-1)


def wire_q_grad(
    u: np.ndarray, q: np.ndarray, actions: np.ndarray, c: float, eps: float, qmax_grad: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interpolated Q and its gradients wrt every ``q_k`` and ``u_k`` (eqs. 21-22).

    Shapes as :func:`wire_q`; returns ``Q`` (...), ``dQ/dq`` (..., n), ``dQ/du`` (..., n, d).
    ``qmax_grad``: "exact" adds the dependence of every ``dist_i`` on ``q_max`` to the best
    wire's gradient; "skip" sets the best wire's ``dQ/dq`` to zero.
    """
    lead = np.broadcast_shapes(u.shape[:-2], q.shape[:-1], actions.shape[:-1])
    work = _Interpolation(lead, *u.shape[-2:])
    dq, du = np.empty((*lead, u.shape[-2])), np.empty((*lead, *u.shape[-2:]))
    best = q.argmax(-1, keepdims=True)
    value = work.grad(u, q, q.max(-1, keepdims=True), best, actions, c, eps, qmax_grad, dq, du)
    return value[..., 0], dq, du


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


class _Interpolation:
    """Preallocated arrays for the interpolator's gradient on wires of shape ``lead + (n, d)``."""

    def __init__(self, lead: tuple[int, ...], n: int, d: int) -> None:
        self.diff, self.sq = np.empty((*lead, n, d)), np.empty((*lead, n, d))
        self.w, self.g, self.tmp = np.empty((*lead, n)), np.empty((*lead, n)), np.empty((*lead, n))
        self.norm, self.value, self.gsum = (np.empty((*lead, 1)) for _ in range(3))
        self.best = np.empty((*lead, n), dtype=bool)
        self.g_column = self.g[..., None]
        self.wires = np.arange(n)

    def dist(self, u: np.ndarray, q: np.ndarray, qmax: np.ndarray, actions: np.ndarray, c: float,
             eps: float) -> np.ndarray:
        """``dist_i`` (eq. 18, returned in ``self.w``) and ``a - u_i`` (in ``self.diff``) for
        ``qmax`` (..., 1), the best wire's value."""
        np.subtract(actions[..., None, :], u, out=self.diff)
        np.multiply(self.diff, self.diff, out=self.sq)
        np.add.reduce(self.sq, axis=-1, out=self.w)
        np.subtract(qmax, q, out=self.tmp)
        self.tmp *= c
        self.w += self.tmp
        self.w += eps
        return self.w

    def grad(self, u: np.ndarray, q: np.ndarray, qmax: np.ndarray, best: np.ndarray,
             actions: np.ndarray, c: float, eps: float, qmax_grad: str, dq: np.ndarray,
             du: np.ndarray) -> np.ndarray:
        """Write ``dQ/dq`` into ``dq`` and ``dQ/du`` into ``du`` (see :func:`wire_q_grad`);
        return ``Q`` (..., 1). ``qmax`` (..., 1) and ``best`` (..., 1), the best wire's value
        and index."""
        w = self.dist(u, q, qmax, actions, c, eps)
        diff, g, tmp, norm, value = self.diff, self.g, self.tmp, self.norm, self.value
        np.divide(_ONE, w, out=w)  # the weights 1 / dist_i
        np.add.reduce(w, axis=-1, keepdims=True, out=norm)
        np.multiply(w, q, out=tmp)
        np.add.reduce(tmp, axis=-1, keepdims=True, out=value)
        value /= norm
        np.subtract(value, q, out=g)  # g: dQ/d dist_i
        g *= w
        g *= w
        g /= norm
        np.divide(w, norm, out=dq)
        np.multiply(g, c, out=tmp)
        dq -= tmp
        np.equal(self.wires, best, out=self.best)
        if qmax_grad == "exact":
            np.add.reduce(g, axis=-1, keepdims=True, out=self.gsum)
            self.gsum *= c
            np.add(dq, self.gsum, out=dq, where=self.best)
        else:
            np.copyto(dq, _ZERO, where=self.best)
        np.multiply(diff, _MINUS_TWO, out=du)
        du *= self.g_column
        return value


class WireNet:
    """The MLP state -> wires. All weights live in one flat vector ``theta``.

    Hidden layer ``i`` computes ``a_{i+1} = f(a_i @ W_i.T + b_i)``, ``f`` the ``activation``
    ("relu": ``max(0, .)``, "tanh"); the output layer is linear and holds ``n * d`` wire-action
    pre-activations (``u = tanh(.)``, so wire actions stay in [-1, 1]) then ``n`` values.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        hidden: tuple[int, ...],
        n_wires: int,
        low: np.ndarray,
        high: np.ndarray,
        theta: np.ndarray | None = None,
        activation: str = "relu",
    ) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        self.state_dim, self.action_dim, self.n_wires = state_dim, action_dim, n_wires
        self.hidden, self.activation = tuple(hidden), activation
        self.low, self.high = low, high
        self._mid, self._scale = (high + low) / 2, 2.0 / (high - low)
        self.sizes = (state_dim, *hidden, n_wires * (action_dim + 1))
        size = sum(o * (i + 1) for i, o in zip(self.sizes[:-1], self.sizes[1:], strict=True))
        self.theta = np.zeros(size) if theta is None else theta
        if self.theta.shape != (size,):
            raise ValueError(f"theta has shape {self.theta.shape}, expected ({size},)")
        self.layers = self.views(self.theta)
        self._transposed = [(w.T, b) for w, b in self.layers]

    def views(self, flat: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(W, b)`` views into ``flat`` (theta, a gradient, a velocity) per layer."""
        layers, at = [], 0
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            w = flat[at : at + fan_in * fan_out].reshape(fan_out, fan_in)
            at += fan_in * fan_out
            layers.append((w, flat[at : at + fan_out]))
            at += fan_out
        return layers

    def copy(self) -> WireNet:
        """An independent network with the same weights."""
        return WireNet(
            self.state_dim,
            self.action_dim,
            self.hidden,
            self.n_wires,
            self.low,
            self.high,
            self.theta.copy(),
            self.activation,
        )

    def forward(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Wires for ``states`` (B, state_dim): ``u`` (B, n, d), ``q`` (B, n), layer inputs."""
        a = self.normalise(states)
        outs = [np.empty((len(a), size)) for size in self.sizes[1:]]
        out = self.propagate(a, outs, [np.zeros_like(z) for z in outs[:-1]])
        nd = self.n_wires * self.action_dim
        u = np.tanh(out[:, :nd]).reshape(len(states), self.n_wires, self.action_dim)
        return u, out[:, nd:], [a, *outs[:-1]]

    def normalise(self, states: np.ndarray) -> np.ndarray:
        """States mapped from [low, high] to [-1, 1], the network's input (a new array)."""
        a = states - self._mid
        a *= self._scale
        return a

    def propagate(self, a: np.ndarray, outs: list[np.ndarray], zeros: list[np.ndarray]
                  ) -> np.ndarray:
        """The output layer's pre-activations (B, n * (d + 1)) for normalised states ``a``
        (B, state_dim); layer ``i``'s output is written into ``outs[i]`` (B, sizes[i + 1]).
        ``zeros``: arrays of zeros like the hidden layers' outputs (numpy's maximum against
        an array is three times faster than against a scalar)."""
        relu = self.activation == "relu"
        for i, ((w_t, b), z) in enumerate(zip(self._transposed, outs, strict=True)):
            np.dot(a, w_t, out=z)
            z += b
            if i < len(zeros):
                if relu:
                    np.maximum(z, zeros[i], out=z)
                else:
                    np.tanh(z, out=z)
            a = z
        return a

    def backward(
        self,
        acts: list[np.ndarray],
        u: np.ndarray,
        du: np.ndarray,
        dq: np.ndarray,
        grads: list[tuple[np.ndarray, np.ndarray]],
    ) -> None:
        """Write dL/dtheta into ``grads`` (:meth:`views` of a buffer), summed over the batch.

        ``du`` (B, n, d) and ``dq`` (B, n) are dL/du and dL/dq; ``acts`` from :meth:`forward`.
        """
        g = np.concatenate([(du * (1.0 - u * u)).reshape(len(dq), -1), dq], axis=1)
        self.backpropagate(g, acts, grads, self.hidden_buffers(len(dq)))

    def hidden_buffers(self, rows: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Arrays for :meth:`backpropagate`: per hidden layer, its gradient and its units'
        derivative on ``rows`` samples."""
        deriv = bool if self.activation == "relu" else float
        return [(np.empty((rows, h)), np.empty((rows, h), dtype=deriv)) for h in self.hidden]

    def backpropagate(
        self,
        g: np.ndarray,
        acts: list[np.ndarray],
        grads: list[tuple[np.ndarray, np.ndarray]],
        hidden: list[tuple[np.ndarray, np.ndarray]],
    ) -> None:
        """Write dL/dtheta into ``grads`` from ``g`` (B, n * (d + 1)), dL/d(output layer
        pre-activations); ``acts``: the layer inputs; ``hidden``: :meth:`hidden_buffers`."""
        relu = self.activation == "relu"
        for i in range(len(self.layers) - 1, -1, -1):
            gw, gb = grads[i]
            np.dot(g.T, acts[i], out=gw)
            np.add.reduce(g, axis=0, out=gb)
            if i:
                below, deriv = hidden[i - 1]
                np.dot(g, self.layers[i][0], out=below)
                a = acts[i]
                if relu:
                    np.greater(a, _ZERO, out=deriv)
                else:
                    np.multiply(a, a, out=deriv)
                    np.subtract(_ONE, deriv, out=deriv)
                below *= deriv
                g = below

    def initialise(self, rng: np.random.Generator, spread: float, q_init: float) -> None:
        """Glorot-uniform weights, zero hidden biases, wire actions spread, values ``q_init``."""
        for w, b in self.layers:
            limit = np.sqrt(6.0 / sum(w.shape))
            w[...] = rng.uniform(-limit, limit, w.shape)
            b[...] = 0.0
        w, b = self.layers[-1]
        w *= _OUT_INIT_SCALE
        nd = self.n_wires * self.action_dim
        layout = spread_layout(self.n_wires, self.action_dim, spread, rng)
        b[:nd] = np.arctanh(layout).ravel()
        b[nd:] = q_init


def spread_layout(n: int, d: int, spread: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` points in [-spread, spread]^d: the most spread of 32 Latin hypercubes (maximin)."""
    best, best_gap = None, -1.0
    for _ in range(32):
        strata = np.argsort(rng.random((d, n)), axis=1).T
        points = (strata + rng.random((n, d))) * (2.0 / n) - 1.0
        gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)[np.triu_indices(n, 1)]
        gap = gaps.min() if gaps.size else 0.0
        if gap > best_gap:
            best, best_gap = points, gap
    return best * spread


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
        self.interpolation = _Interpolation((m,), n, d)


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
