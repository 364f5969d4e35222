"""Measure NeuralRTI (Dulecha et al. 2020) on SynthRTI sets, on the protocol of eval_synthrti.py.

usage: python scripts/eval_neuralrti.py SYNTHRTI_ROOT --sets Single/Object2/material1 ... [--epochs 2] [--json out.json]

NeuralRTI stores a 9-number code per pixel and decodes it, with the light's (x, y), by a small MLP
shared by all pixels.  This is its published network and training (github univr-GRAIL/NeuralRTI,
modules/model/neural_model.py and train.py), written again in numpy so that the measurement needs
nothing this project does not install: encoder 3N -> 150 -> 150 -> 150 -> 9 and decoder 9 + 2 ->
50 -> 50 -> 3 (ELU between layers, PyTorch's default initialisation); the samples are (pixel,
light) pairs, the encoder reading the pixel's values at all N training lights (divided by 256) and
the decoder predicting its value at one; mean squared error, Adam with AMSGrad at lr 1e-2, batches of
64, 90% of the samples in one shuffled order (the other 10% are its validation split), ``--epochs``
passes (the published params.py trains one; early stopping and the learning-rate schedule act after
more).  Fitted on Dome/ (49 lights), the score is the mean over Test/'s 20 photos of each one's PSNR
(8-bit RGB), as eval_synthrti.py reports it.  SynthRTI has no licence; nothing of it is in this
repository.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cbm.fitting.capture.load import load_capture
from cbm.fitting.core.progress import Progress
from cbm.fitting.evaluation.metrics import error_stats

ENCODER = (150, 150, 150, 9)
DECODER = (50, 50, 3)
LR, BETAS, EPS, BATCH = 1e-2, (0.9, 0.999), 1e-8, 64


def layers(rng: np.random.Generator, sizes: tuple[int, ...]) -> list[np.ndarray]:
    """Weights and biases [W0, b0, W1, b1, ...] of dense layers sizes[0] -> sizes[1] -> ..., each
    uniform in +-1/sqrt(fan_in) (PyTorch's nn.Linear default)."""
    out = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        bound = 1.0 / np.sqrt(fan_in)
        out += [rng.uniform(-bound, bound, (fan_in, fan_out)).astype(np.float32)]
        out += [rng.uniform(-bound, bound, fan_out).astype(np.float32)]
    return out


def forward(params: list[np.ndarray], x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The MLP (ELU between layers, the last linear) at x (B, in); returns its output and the
    inputs of each layer (for :func:`backward`)."""
    seen = []
    h = x
    for i in range(0, len(params), 2):
        seen.append(h)
        h = h @ params[i] + params[i + 1]
        if i + 2 < len(params):
            h = np.where(h > 0, h, np.expm1(np.minimum(h, 0)))
    return h, seen


def backward(params: list[np.ndarray], seen: list[np.ndarray], grad: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Gradients of the parameters and of the input, given the output's gradient ``grad``."""
    grads = [None] * len(params)
    for k in range(len(params) // 2 - 1, -1, -1):
        i = 2 * k
        h = seen[k]
        grads[i] = h.T @ grad
        grads[i + 1] = grad.sum(0)
        grad = grad @ params[i].T
        if k > 0:  # through the ELU that made h: f' = 1 above 0, f(z) + 1 = h + 1 below
            grad = grad * np.where(h > 0, 1.0, h + 1.0).astype(np.float32)
    return grads, grad


class Adam:
    """torch.optim.Adam(lr, betas, eps, amsgrad=True)."""

    def __init__(self, params: list[np.ndarray]):
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]
        self.vmax = [np.zeros_like(p) for p in params]
        self.t = 0

    def step(self, params: list[np.ndarray], grads: list[np.ndarray]) -> None:
        self.t += 1
        b1, b2 = BETAS
        c1, c2 = 1 - b1**self.t, np.sqrt(1 - b2**self.t)
        for p, g, m, v, vm in zip(params, grads, self.m, self.v, self.vmax):
            m *= b1
            m += (1 - b1) * g
            v *= b2
            v += (1 - b2) * g * g
            np.maximum(vm, v, out=vm)
            p -= (LR / c1) * m / (np.sqrt(vm) / c2 + EPS)


def loss_and_grads(enc, dec, x, light, target):
    code, enc_seen = forward(enc, x)
    out, dec_seen = forward(dec, np.concatenate([code, light], 1))
    diff = out - target
    g_dec, g_in = backward(dec, dec_seen, (2.0 / diff.size) * diff)
    g_enc, _ = backward(enc, enc_seen, np.ascontiguousarray(g_in[:, : code.shape[1]]))
    return float((diff * diff).mean()), g_enc, g_dec


def train(samples: np.ndarray, lights: np.ndarray, epochs: int, seed: int = 42, progress: bool = True):
    """samples (P, N, 3) in [0, 1), lights (N, 2): the trained encoder and decoder parameters."""
    p, n, _ = samples.shape
    rng = np.random.default_rng(seed)
    enc = layers(rng, (3 * n, *ENCODER))
    dec = layers(rng, (ENCODER[-1] + 2, *DECODER))
    opt_e, opt_d = Adam(enc), Adam(dec)
    order = rng.permutation(p * n)
    order = order[: int(0.9 * order.size)]  # the validation tenth is not trained on
    flat = samples.reshape(p, -1)
    steps = -(-order.size // BATCH)
    with Progress(epochs * steps, "NeuralRTI", enabled=progress) as bar:
        for _ in range(epochs):
            for s in range(steps):
                idx = order[s * BATCH : (s + 1) * BATCH]
                px, li = idx % p, idx // p
                _, g_enc, g_dec = loss_and_grads(enc, dec, flat[px], lights[li], samples[px, li])
                opt_e.step(enc, g_enc)
                opt_d.step(dec, g_dec)
                bar.advance()
    return enc, dec


def relight(enc, dec, samples: np.ndarray, lights: np.ndarray) -> np.ndarray:
    """(M, P, 3) display values in [0, 1] at lights (M, 2)."""
    code = np.concatenate([forward(enc, c)[0] for c in np.array_split(samples.reshape(len(samples), -1), 32)])
    out = [
        np.clip(forward(dec, np.concatenate([code, np.broadcast_to(l, (len(code), 2))], 1))[0], 0, 1) for l in lights
    ]
    return np.stack(out)


def display_stack(capture) -> np.ndarray:
    """A capture's photos as (P, N, 3) 8-bit values / 256 (NeuralRTI's input scaling)."""
    t = capture.tile(0, capture.shape[0], "display")
    return np.ascontiguousarray(
        np.round(t.full * 255).reshape(capture.n_lights, -1, 3).transpose(1, 0, 2) / 256.0
    ).astype(np.float32)


def mean_psnr(renders: np.ndarray, photos: np.ndarray) -> float:
    """Mean over photos of each one's PSNR (:func:`cbm.fitting.evaluation.metrics.error_stats`, 8-bit), renders
    and photos (M, P, 3) display values in [0, 1]; the renders rounded to 8 bits first, as a viewer
    shows them (the CBM's figures in eval_synthrti.py are not: that costs NeuralRTI up to about 0.1 dB)."""
    return float(np.mean([error_stats(np.round(r * 255) / 255, ph, "linear").psnr for r, ph in zip(renders, photos)]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", type=Path)
    ap.add_argument("--sets", nargs="+", required=True, help="sets under ROOT, e.g. Single/Object2/material1")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    results = {}
    for name in a.sets:
        dome, test = load_capture(a.root / name / "Dome" / "dirs.lp"), load_capture(a.root / name / "Test" / "dirs.lp")
        samples = display_stack(dome)
        t0 = time.perf_counter()
        enc, dec = train(samples, dome.directions[:, :2].astype(np.float32), a.epochs)
        seconds = time.perf_counter() - t0
        photos = display_stack(test).transpose(1, 0, 2) * (256.0 / 255.0)
        psnr = mean_psnr(
            relight(enc, dec, samples, test.directions[:, :2].astype(np.float32)) * (256.0 / 255.0), photos
        )
        results[name] = {"psnr_mean": psnr, "seconds": seconds, "epochs": a.epochs}
        print(f"{name:28s} NeuralRTI ({a.epochs} epochs) {psnr:.2f} dB, trained in {seconds:.0f} s", flush=True)
        if a.json:  # after each set: a long run's first sets are kept if it stops
            a.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
