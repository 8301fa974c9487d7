"""The Q networks: pitch in, ReLU hidden layers, one linear Q value per action out; and
their batched update, which takes minibatch arrays and knows no agent.

Several DQN runs of one network shape and minibatch recipe (:func:`batch_key`) train as
one computation, :class:`StackedNetworks`: their parameters stacked as rows (R, P), each
row with its own Adam moments, Adam step count, learning rate, alpha, gamma and target
network. A minibatch update is one batched torch computation: the targets and the fit
chunks of every row at once with ``bmm``, the gradients by hand (:func:`backward`) and
Adam over the stacked parameters. Every operation acts on each row's slice alone and is
elementwise, a reduction along a row's own axis or one ``bmm`` item, so a run's numbers
do not depend on which rows it is stacked with (tested bit for bit).

A network's saved form is the state dict of ``nn.Sequential(Linear, ReLU, ...,
Linear)`` under ``net.``: ``net.0.weight``, ``net.0.bias``, ``net.2.weight``, ...
(:func:`state_dict_keys`), loaded with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

#: Adam's constants (PyTorch's defaults; the notebook's Keras Adam differs only in eps).
ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


def hidden_label(hidden: tuple[int, ...]) -> str:
    """A network's hidden widths as the tables write them: ``(20, 20)`` -> ``20x20``."""
    return "x".join(map(str, hidden))


def layer_shapes(hidden: tuple[int, ...], n_actions: int) -> list[tuple[int, int]]:
    """(out, in) of each linear layer: pitch in, Q values out."""
    widths = (1, *hidden, n_actions)
    return list(zip(widths[1:], widths[:-1], strict=True))


def state_dict_keys(n_layers: int) -> list[tuple[str, str]]:
    """(weight key, bias key) of each linear layer in a saved network."""
    return [(f"net.{2 * k}.weight", f"net.{2 * k}.bias") for k in range(n_layers)]


def weights_of(state: dict, n_layers: int | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) per linear layer of a saved network, as float64 numpy arrays."""
    n = n_layers if n_layers is not None else sum(k.endswith(".weight") for k in state)
    return [
        (state[w].detach().double().numpy().copy(), state[b].detach().double().numpy().copy())
        for w, b in state_dict_keys(n)
    ]


def initial_parameters(
    hidden: tuple[int, ...], n_actions: int, generator: torch.Generator
) -> torch.Tensor:
    """One network's initial parameters as a flat float64 vector, drawn from ``generator``.

    PyTorch's default for ``nn.Linear`` (U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for weights
    and biases), layer by layer, weight then bias, in the order of :func:`layer_shapes`.
    The run's own generator draws them, so a run's weights do not depend on what else
    its process computes.
    """
    parts = []
    for out, fan_in in layer_shapes(hidden, n_actions):
        bound = 1.0 / math.sqrt(fan_in)
        for shape in ((out, fan_in), (out,)):
            t = torch.empty(shape, dtype=torch.float64).uniform_(-bound, bound, generator=generator)
            parts.append(t.reshape(-1))
    return torch.cat(parts)


def batch_key(cfg) -> tuple:
    """What DQN runs must share to be trained as one stack (:class:`StackedNetworks`): the
    network's shape and the minibatch computation (loss, target rule, minibatch and fit
    sizes, whether there is a target network). Everything else (alpha, gamma, lr,
    memory, exploration, the target network's period, the scenario) is per run."""
    return (
        cfg.hidden,
        len(cfg.actions),
        cfg.loss,
        cfg.target_rule,
        cfg.batch,
        cfg.fit_batch,
        cfg.target_update > 0,
    )


def layers(flat: torch.Tensor, shapes) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """(W (R, out, in), b (R, out)) views of each layer into stacked parameters (R, P)."""
    n, off, out = flat.shape[0], 0, []
    for o, i in shapes:
        w = flat[:, off : off + o * i].view(n, o, i)
        off += o * i
        out.append((w, flat[:, off : off + o]))
        off += o
    return out


def forward(stack, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Q values (R, n, A) of stacked networks (:func:`layers`) for inputs ``x`` (R, n, 1),
    and each layer's input (what the backward pass needs).

    The first layer (one input) is an elementwise product; the others are ``bmm``, then
    the bias added and ReLU applied in place. Each run's numbers come from its own slice
    only, in the same operations whatever the stack (``tests/test_batch.py``).
    """
    w, b = stack[0]
    z = (x * w.transpose(1, 2)).add_(b.unsqueeze(1))
    hs = [x]
    for w, b in stack[1:]:
        h = z.relu_()
        hs.append(h)
        z = torch.bmm(h, w.transpose(1, 2)).add_(b.unsqueeze(1))
    return z, hs


def loss_and_grad(loss: str, q: torch.Tensor, y: torch.Tensor):
    """Per-run mean loss (R,) and its gradient with respect to ``q`` (R, n, A)."""
    d = q - y
    count = d.shape[1] * d.shape[2]
    if loss == "l1":
        ell, g = d.abs(), d.sign()
    elif loss == "huber":  # SmoothL1Loss, beta 1: its derivative is d clipped to +-1
        ad = d.abs()
        ell = torch.where(ad < 1.0, 0.5 * d * d, ad - 0.5)
        g = d.clamp(-1.0, 1.0)
    else:
        ell, g = d * d, 2.0 * d
    return ell.sum((1, 2)) / count, g / count


_relu_backward = torch.ops.aten.threshold_backward.default


def backward(stack, hs, dq: torch.Tensor) -> torch.Tensor:
    """Gradients of stacked networks (R, P), by hand: the chain rule through ReLU layers."""
    n = dq.shape[0]
    parts: list[torch.Tensor] = []
    d = dq
    for k in range(len(stack) - 1, -1, -1):
        parts += [d.sum(1), torch.bmm(d.transpose(1, 2), hs[k]).reshape(n, -1)]
        if k:  # through layer k's weights, then ReLU's derivative (0 where z <= 0)
            d = _relu_backward(torch.bmm(d, stack[k][0]), hs[k], 0.0)
    return torch.cat(parts[::-1], dim=1)


def column(values: Sequence[float]) -> torch.Tensor:
    """Per-row scalars as a float64 column (R, 1)."""
    return torch.tensor(values, dtype=torch.float64).unsqueeze(1)


class StackedNetworks:
    """The networks of several runs of one :func:`batch_key`, as rows of one stack.

    Args:
        key: the runs' :func:`batch_key` (the shape and the minibatch recipe).
        rows: one dict per row: ``flat`` (P,) parameters, ``m``/``v`` Adam moments,
            ``target`` parameters (None without a target network), ``adam_steps``,
            and the row's ``lr``, ``alpha`` and ``gamma``.
    """

    def __init__(self, key: tuple, rows: Sequence[dict]):
        hidden, n_actions, self.loss, self.rule, self.batch, self.fit_batch, target = key
        self.key = key
        self.shapes = layer_shapes(hidden, n_actions)
        self.flat = torch.stack([r["flat"] for r in rows])
        self.m = torch.stack([r["m"] for r in rows])
        self.v = torch.stack([r["v"] for r in rows])
        self.target = torch.stack([r["target"] for r in rows]) if target else None
        self.adam_steps = [r["adam_steps"] for r in rows]
        self.lr = [r["lr"] for r in rows]
        self.gamma = column([r["gamma"] for r in rows])
        self.alpha = column([r["alpha"] for r in rows])
        self.flat_np = self.flat.numpy()

    @staticmethod
    def new_row(flat: torch.Tensor, lr: float, alpha: float, gamma: float) -> dict:
        """A fresh row: initial parameters ``flat`` (P,), no Adam step yet."""
        zero = torch.zeros_like(flat)
        return {
            "flat": flat,
            "m": zero,
            "v": zero.clone(),
            "target": flat.clone(),
            "adam_steps": 0,
            "lr": lr,
            "alpha": alpha,
            "gamma": gamma,
        }

    def __len__(self) -> int:
        return self.flat.shape[0]

    def row(self, i: int) -> dict:
        """Row ``i``'s state (copies), for :meth:`new_row`'s form."""
        return {
            "flat": self.flat[i].clone(),
            "m": self.m[i].clone(),
            "v": self.v[i].clone(),
            "target": self.target[i].clone() if self.target is not None else None,
            "adam_steps": self.adam_steps[i],
            "lr": self.lr[i],
            "alpha": float(self.alpha[i, 0]),
            "gamma": float(self.gamma[i, 0]),
        }

    def keep(self, rows: Sequence[int]) -> None:
        """Keeps only ``rows``, in this order (they become rows 0, 1, ...)."""
        idx = torch.tensor(list(rows))
        self.flat, self.m, self.v = self.flat[idx], self.m[idx], self.v[idx]
        if self.target is not None:
            self.target = self.target[idx]
        self.adam_steps = [self.adam_steps[i] for i in rows]
        self.lr = [self.lr[i] for i in rows]
        self.gamma, self.alpha = self.gamma[idx], self.alpha[idx]
        self.flat_np = self.flat.numpy()

    def numpy_weights(self, i: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """(W, b) per layer of row ``i`` as numpy views (valid until the next update)."""
        flat, off, out = self.flat_np[i], 0, []
        for o, k in self.shapes:
            w = flat[off : off + o * k].reshape(o, k)
            off += o * k
            out.append((w, flat[off : off + o]))
            off += o
        return out

    def state_dict(self, i: int) -> dict[str, torch.Tensor]:
        """Row ``i``'s network in the saved form (:func:`state_dict_keys`)."""
        out = {}
        for (wk, bk), (w, b) in zip(
            state_dict_keys(len(self.shapes)), self.numpy_weights(i), strict=True
        ):
            out[wk] = torch.from_numpy(w.copy())
            out[bk] = torch.from_numpy(b.copy())
        return out

    def load_state_dict(self, i: int, state: dict) -> None:
        """Sets row ``i``'s network (and its target network) from a saved network."""
        parts = []
        for wk, bk in state_dict_keys(len(self.shapes)):
            parts += [state[wk].reshape(-1), state[bk]]
        self.flat[i] = torch.cat(parts).to(torch.float64)
        if self.target is not None:
            self.target[i] = self.flat[i]

    def is_finite(self, i: int) -> bool:
        """False once any weight of row ``i`` is non-finite."""
        return bool(torch.isfinite(self.flat[i]).all())

    def copy_target(self, rows: Sequence[int]) -> None:
        """The target network of each row in ``rows`` becomes its current network."""
        for i in rows:
            self.target[i] = self.flat[i]

    def targets(self, rows: torch.Tensor | None, batch: tuple) -> tuple:
        """Inputs (R, n, 1), target Q rows (R, n, A) of a minibatch (Algorithm 2), and
        the forward pass of the current networks on the inputs (pre-activations and
        layer inputs), which the fit's first chunk reuses: one forward pass computes
        Q(s) and the bootstrap values (the networks and the target networks stacked,
        or s and s' stacked when there is no target network).

        Args:
            rows: the rows the minibatch is for (None: every row).
            batch: s, a, r, s', done, each (R, n).
        """
        s, act, r, s2, done = batch
        flat = self.flat if rows is None else self.flat[rows]
        gamma = self.gamma if rows is None else self.gamma[rows]
        x, x2 = s.unsqueeze(2), s2.unsqueeze(2)
        n, size = s.shape
        if self.target is None:  # bootstrap from the network itself
            q, hs = forward(layers(flat, self.shapes), torch.cat((x, x2), dim=1))
            q, q2, hs = q[:, :size], q[:, size:], [h[:, :size] for h in hs]
        else:
            tgt = self.target if rows is None else self.target[rows]
            both = torch.cat((flat, tgt))
            q, hs = forward(layers(both, self.shapes), torch.cat((x, x2)))
            q, q2, hs = q[:n], q[n:], [h[:n] for h in hs]
        ret = torch.where(done, r, r + gamma * q2.amax(2))
        a = act.unsqueeze(2)
        if self.rule == "authors":
            alpha = self.alpha if rows is None else self.alpha[rows]
            val = q.gather(2, a) + alpha.unsqueeze(2) * ret.unsqueeze(2)
        else:
            val = ret.unsqueeze(2)
        return x, q.scatter(2, a, val), (q, hs)

    def train_step(self, rows: Sequence[int], batch: tuple) -> list[float]:
        """One minibatch update of each row in ``rows`` (increasing), fitted in
        ``fit_batch`` chunks with one Adam step each (Keras' ``fit``); returns each row's
        mean loss over the minibatch."""
        full = len(rows) == len(self)
        idx = None if full else torch.tensor(list(rows))
        # Targets from the weights before the fit, as Keras computes them.
        x, y, (q, hs) = self.targets(idx, batch)
        flat, m, v = (
            (self.flat, self.m, self.v) if full else (t[idx] for t in (self.flat, self.m, self.v))
        )
        stack = layers(flat, self.shapes)
        b1, b2 = ADAM_BETAS
        fit = self.fit_batch
        total = torch.zeros(len(rows), dtype=torch.float64)
        for start in range(0, self.batch, fit):
            chunk = slice(start, start + fit)
            if start:  # the first chunk's forward pass is the targets' (same weights)
                q, hs = forward(stack, x[:, chunk])
            else:
                q, hs = q[:, chunk], [h[:, chunk] for h in hs]
            loss, dq = loss_and_grad(self.loss, q, y[:, chunk])
            g = backward(stack, hs, dq)
            total += loss * dq.shape[1]
            corr, lr = [], []
            for i in rows:
                t = self.adam_steps[i] = self.adam_steps[i] + 1
                corr.append(math.sqrt(1.0 - b2**t))
                lr.append(self.lr[i] / (1.0 - b1**t))
            # Adam in elementary operations (no fused kernels: each element is rounded
            # the same way wherever it sits in the stacked tensor).
            m.mul_(b1).add_(g * (1.0 - b1))
            v.mul_(b2).add_(g * g * (1.0 - b2))
            denom = v.sqrt().div_(column(corr)).add_(ADAM_EPS)
            flat.sub_(m.div(denom).mul_(column(lr)))
        if not full:
            self.flat[idx], self.m[idx], self.v[idx] = flat, m, v
        return (total / self.batch).tolist()
