"""The wire-fitting network (Gaskett et al. 1999): an MLP from a state to ``n`` wires, and the
interpolator that gives any action's value from them (seed eqs. 15-18) with its gradients (eqs.
20-22). :mod:`robotctl.learners.wirefit` learns with it.

    Q(x, u) = wsum / norm,   wsum = sum_i q_i / dist_i,   norm = sum_i 1 / dist_i
    dist_i  = ||u - u_i||^2 + c (q_max - q_i) + eps
"""

from __future__ import annotations

import numpy as np

ACTIVATIONS = ("relu", "tanh")

# Scalars of the ufunc calls as numpy floats: numpy converts a Python float anew at each call,
# which costs about as much as the call itself on these small arrays.
_ZERO, _ONE, _MINUS_TWO = np.float64(0.0), np.float64(1.0), np.float64(-2.0)

# Output weights start this much smaller than Glorot, so every state starts with the spread
# wire layout of the output biases (field notes: wires spread over the action space mattered).
_OUT_INIT_SCALE = 0.1


def wire_q(u: np.ndarray, q: np.ndarray, actions: np.ndarray, c: float, eps: float) -> np.ndarray:
    """Interpolated Q (eqs. 15-18). ``u`` (..., n, d), ``q`` (..., n), ``actions`` (..., d)."""
    lead = np.broadcast_shapes(u.shape[:-2], q.shape[:-1], actions.shape[:-1])
    dist = Interpolation(lead, *u.shape[-2:]).dist(u, q, q.max(-1, keepdims=True), actions, c,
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
    work = Interpolation(lead, *u.shape[-2:])
    dq, du = np.empty((*lead, u.shape[-2])), np.empty((*lead, *u.shape[-2:]))
    best = q.argmax(-1, keepdims=True)
    value = work.grad(u, q, q.max(-1, keepdims=True), best, actions, c, eps, qmax_grad, dq, du)
    return value[..., 0], dq, du


class Interpolation:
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
